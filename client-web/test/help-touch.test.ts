// The help lists touch's gestures beside the mouse's, and the handles both drag.
import { describe, expect, it } from "vitest";
import { helpRows } from "../src/help";

describe("help overlay, touch", () => {
  const rows = new Map(helpRows());

  it("says what one and two fingers do on the view", () => {
    expect(rows.get("one finger, drag")).toBe("orbit: rotate");
    expect(rows.get("two fingers, pinch / drag")).toBe("orbit: zoom / pan");
  });

  it("says a finger drags a curve's point or a clip box handle, as the mouse does", () => {
    expect(rows.get("a finger on a curve's point or a clip box handle, drag")).toBe(rows.get("drag, on a curve's point or a clip box handle"));
  });
});

import { describe, expect, it } from "vitest";
import { STANDARD_MAPPING } from "../src/gamepad";
import { helpRows } from "../src/help";

describe("help overlay", () => {
  const rows = new Map(helpRows());

  it("lists the keys of an action together, steering ones as fly mode's", () => {
    expect(rows.get("W / ↑")).toBe("fly: forward");
    expect(rows.get("←")).toBe("fly: turn left");
    expect(rows.get("F")).toBe("switch orbit / fly mode");
    expect(rows.get("Shift")).toBe("four times faster");
  });

  it("shows every bound key once, and every pad control", () => {
    const keys = helpRows().filter(([k]) => !k.includes(",") && !k.startsWith("gamepad") && !k.includes("click"))
      .flatMap(([k]) => k.split(" / "));
    expect(keys.sort()).toEqual(["?", "A", "D", "E", "Esc", "F", "Q", "S", "Shift", "W", "↑", "→", "↓", "←"].sort());
    for (const m of STANDARD_MAPPING) expect(rows.has(`gamepad ${m.label}`)).toBe(true);
    expect(rows.get("gamepad left trigger (L2)")).toBe("back");
  });
});

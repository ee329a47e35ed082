import { describe, expect, it } from "vitest";
import { heldMotion, isHeld, isPress, KEY_BINDINGS, keyAction, keyName } from "../src/actions";
import { still } from "../src/camera";

const held = (...keys: string[]) => new Set(keys.map(keyName));

describe("key bindings", () => {
  it("name the same actions with or without Shift", () => {
    expect(keyAction("w")).toBe("forward");
    expect(keyAction("W")).toBe("forward");
    expect(keyAction("ArrowUp")).toBe("forward");
    expect(keyAction("F")).toBe("toggle-fly");
    expect(keyAction("?")).toBe("toggle-help");
    expect(keyAction("Escape")).toBe("close-help");
    expect(keyAction("Shift")).toBe("faster");
    expect(keyAction("x")).toBeUndefined();
  });

  it("tell presses from held actions", () => {
    expect(isPress("toggle-fly")).toBe(true);
    expect(isPress("forward")).toBe(false);
    expect(isPress("faster")).toBe(false);
  });

  it("bind keys by their lower-case name", () => {
    for (const key of Object.keys(KEY_BINDINGS)) expect(key).toBe(keyName(key));
  });
});

describe("held keys", () => {
  it("drive each degree of freedom by -1, 0 or 1", () => {
    expect(heldMotion(held("w", "ArrowUp")).forward).toBe(1); // two keys, one action
    expect(heldMotion(held("w", "s")).forward).toBe(0);
    expect(heldMotion(held("ArrowDown")).forward).toBe(-1);
    const m = heldMotion(held("a", "e", "ArrowRight"));
    expect(m).toEqual({ ...still(), strafeX: -1, strafeY: 1, yaw: 1 });
    expect(heldMotion(held("d", "q", "ArrowLeft"))).toEqual({ ...still(), strafeX: 1, strafeY: -1, yaw: -1 });
  });

  it("leave presses, Shift and unbound keys out of the motion", () => {
    expect(heldMotion(held("f", "?", "Shift", "x", "Control"))).toEqual(still());
  });

  it("make Shift the faster action", () => {
    expect(isHeld(held("w", "Shift"), "faster")).toBe(true);
    expect(isHeld(held("w"), "faster")).toBe(false);
  });
});

import { describe, expect, it } from "vitest";
import { deadZone, motionFromPad } from "../src/gamepad";

const pad = (axes: number[], pressed: Record<number, number> = {}) => ({
  axes,
  buttons: Array.from({ length: 17 }, (_, i) => ({ value: pressed[i] ?? 0, pressed: (pressed[i] ?? 0) > 0.5 })),
});

describe("gamepad mapping", () => {
  it("has a dead zone and rescales beyond it", () => {
    expect(deadZone(0.1, 0.15)).toBe(0);
    expect(deadZone(-0.15, 0.15)).toBe(0);
    expect(deadZone(1, 0.15)).toBe(1);
    expect(deadZone(-0.575, 0.15)).toBeCloseTo(-0.5, 6);
    expect(deadZone(NaN, 0.15)).toBe(0);
  });

  it("maps sticks, triggers and shoulders to six degrees of freedom", () => {
    const m = motionFromPad(pad([1, -1, 0.5, 0.05], { 7: 1, 4: 1 }));
    expect(m.strafeX).toBe(1);
    expect(m.strafeY).toBe(1); // stick up is -1 on the axis
    expect(m.yaw).toBeCloseTo((0.5 - 0.15) / 0.85, 6);
    expect(m.pitch).toBe(0); // inside the dead zone
    expect(m.forward).toBe(1);
    expect(m.roll).toBe(-1);
    const back = motionFromPad(pad([0, 0, 0, 0], { 6: 1, 7: 0.5 }));
    expect(back.forward).toBeCloseTo(-1 + (0.5 - 0.15) / 0.85, 6);
  });

  it("is still when centred", () => {
    const m = motionFromPad(pad([0.02, -0.03, 0, 0]));
    expect(Object.values(m).every((v) => v === 0)).toBe(true);
  });
});

import { describe, expect, it } from "vitest";
import { centre, fly, frame, halfDiagonal, length, still, sub, valid, volumeBox } from "../src/camera";
import { orbitCamera } from "./orbit";

const box = volumeBox([256, 256, 108], [0.9570312, 0.9570312, 1.5]);

describe("camera", () => {
  it("places the volume box as the core does", () => {
    expect(box.hi[0]).toBeCloseTo(255 * 0.9570312, 4);
    expect(box.hi[2]).toBeCloseTo(107 * 1.5, 4);
  });

  it("orbits (the tests' cameras) at the given distance in half diagonals, looking at the centre", () => {
    const c = orbitCamera(box, 30, 20, 3);
    expect(length(sub(c.eye, c.center))).toBeCloseTo(3 * halfDiagonal(box), 4);
    expect(c.center).toEqual(centre(box));
    const f = frame(c);
    expect(Math.abs(f.up[1])).toBeGreaterThan(0.9); // +Y stays up at moderate elevation
    // Azimuth 0, elevation 0: on +Z of the centre.
    const front = orbitCamera(box, 0, 0, 2);
    expect(front.eye[2]).toBeGreaterThan(front.center[2]);
    expect(front.eye[0]).toBeCloseTo(front.center[0], 6);
  });

  it("flies forward along the view, keeping the distance to the centre", () => {
    const c = orbitCamera(box, 0, 0, 2);
    const d0 = length(sub(c.center, c.eye));
    const after = fly(c, { ...still(), forward: 1 }, 0.5, 10);
    expect(after.eye[2]).toBeCloseTo(c.eye[2] - 5, 6);
    expect(length(sub(after.center, after.eye))).toBeCloseTo(d0, 6);
  });

  it("turns right with positive yaw and rolls about the view", () => {
    const c = orbitCamera(box, 0, 0, 2); // looking along -Z, right is +X
    const turned = fly(c, { ...still(), yaw: 1 }, 0.5, 0); // 45 degrees
    const f = frame(turned).forward;
    expect(f[0]).toBeCloseTo(Math.SQRT1_2, 5);
    expect(f[2]).toBeCloseTo(-Math.SQRT1_2, 5);
    const rolled = fly(c, { ...still(), roll: 1 }, 1, 0); // 90 degrees clockwise
    expect(frame(rolled).up[0]).toBeCloseTo(1, 5);
  });

  it("refuses NaN and degenerate cameras", () => {
    const c = orbitCamera(box, 0, 0, 2);
    expect(valid(c)).toBe(true);
    expect(valid({ ...c, eye: [NaN, 0, 0] })).toBe(false);
    expect(valid({ ...c, eye: c.center })).toBe(false);
    expect(valid({ ...c, up: sub(c.center, c.eye) })).toBe(false);
    expect(valid({ ...c, fov: 180 })).toBe(false);
  });
});

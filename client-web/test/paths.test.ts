import { describe, expect, it } from "vitest";
import { Cam, frame, length, orbitCamera, sub, volumeBox } from "../src/camera";
import { cameraAt, duration, Keyframe, Recorder } from "../src/paths";

const box = volumeBox([64, 64, 64], [1, 1, 1]);
const orbit = (n: number, seconds: number): Keyframe[] =>
  Array.from({ length: n }, (_, i) => ({ t: (seconds * i) / (n - 1), camera: orbitCamera(box, (360 * i) / n, 0, 3) }));

describe("keyframe interpolation", () => {
  it("passes through every keyframe at its time", () => {
    const path = orbit(6, 5);
    for (const k of path) {
      const c = cameraAt(path, k.t);
      for (let a = 0; a < 3; a++) expect(c.eye[a]).toBeCloseTo(k.camera.eye[a], 6);
      expect(frame(c).forward[0]).toBeCloseTo(frame(k.camera).forward[0], 6);
    }
    expect(duration(path)).toBe(5);
  });

  it("is smooth between keyframes: the eye stays near the orbit and looks at the centre", () => {
    const path = orbit(24, 23);
    const r = length(sub(path[0].camera.eye, path[0].camera.center));
    for (let t = 0; t <= 23; t += 0.1) {
      const c = cameraAt(path, t);
      // A cubic through 15-degree steps of a circle stays within 1% of its radius.
      expect(Math.abs(length(sub(c.eye, path[0].camera.center)) - r) / r).toBeLessThan(0.01);
      const toCentre = sub(path[0].camera.center, c.eye);
      const f = frame(c).forward;
      const cos = (f[0] * toCentre[0] + f[1] * toCentre[1] + f[2] * toCentre[2]) / length(toCentre);
      expect(cos).toBeGreaterThan(0.99);
    }
  });

  it("clamps outside the path and holds a single keyframe", () => {
    const path = orbit(3, 2);
    expect(cameraAt(path, -1).eye).toEqual(path[0].camera.eye);
    expect(cameraAt(path, 9).eye).toEqual(path[2].camera.eye);
    expect(cameraAt([path[1]], 0.5).eye).toEqual(path[1].camera.eye);
  });
});

describe("recorder", () => {
  it("keeps a keyframe at most `hz` times a second, with increasing times", () => {
    const rec = new Recorder(10);
    const cam: Cam = orbitCamera(box, 0, 0, 3);
    rec.begin(1000, cam);
    for (let ms = 1000; ms <= 3000; ms += 16) rec.add(ms, cam);
    const keys = rec.end(3000, cam);
    expect(keys[0].t).toBe(0);
    expect(keys[keys.length - 1].t).toBeCloseTo(2, 6);
    expect(keys.length).toBeGreaterThanOrEqual(19);
    expect(keys.length).toBeLessThanOrEqual(22);
    for (let i = 1; i < keys.length; i++) expect(keys[i].t).toBeGreaterThan(keys[i - 1].t);
  });
});

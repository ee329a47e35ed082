import { describe, expect, it } from "vitest";
import { Cam, volumeBox } from "../src/camera";
import { Recorder } from "../src/paths";
import { orbitCamera } from "./orbit";

const box = volumeBox([64, 64, 64], [1, 1, 1]);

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

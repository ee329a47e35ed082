import { describe, expect, it } from "vitest";
import { centre, dot, halfDiagonal, volumeBox } from "../src/camera";
import { clipOffset, draggedDepth, facing } from "../src/clip";
import { orbitCamera } from "./orbit";

const box = volumeBox([65, 33, 17], [1, 2, 3]);

describe("clip plane", () => {
  it("faces the camera: the normal points from the centre towards the eye", () => {
    const cam = orbitCamera(box, 0, 0, 3); // on +Z of the centre
    const n = facing(cam);
    expect(n[0]).toBeCloseTo(0, 9);
    expect(n[1]).toBeCloseTo(0, 9);
    expect(n[2]).toBeCloseTo(1, 9);
  });

  it("passes through the centre at depth 0 and a half diagonal nearer at depth 1", () => {
    const n = facing(orbitCamera(box, 40, 25, 3));
    expect(clipOffset(n, box, 0)).toBeCloseTo(dot(n, centre(box)), 9);
    expect(clipOffset(n, box, 1) - clipOffset(n, box, 0)).toBeCloseTo(halfDiagonal(box), 9);
  });

  it("moves a step towards the viewer per two pixels dragged up, within -100..100", () => {
    expect(draggedDepth(0, 100)).toBe(50);
    expect(draggedDepth(10, -30)).toBe(-5);
    expect(draggedDepth(90, 100)).toBe(100);
    expect(draggedDepth(-90, -100)).toBe(-100);
  });
});

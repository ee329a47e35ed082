// The clip box's maths: handles drawn where the faces' centres project, a press picks the nearest
// (the nearer one of two on top of each other), a drag moves the face along its axis to where the
// pointer's ray passes nearest, within the volume's bounds and short of the opposite face.
import { describe, expect, it } from "vitest";
import { volumeBox, type Box } from "../src/camera";
import { alongAxis, copyBox, faceCentre, moveFace, pickFace, project, rayThrough, within } from "../src/clip-box";
import { orbitCamera } from "./orbit";

const volume: Box = volumeBox([65, 33, 17], [1, 2, 3]); // (0,0,0) to (64, 64, 48)
const size = { width: 800, height: 500 };

describe("clip box", () => {
  it("projects and casts rays as inverses: the centre at the middle, a ray back through a point", () => {
    const cam = orbitCamera(volume, 30, 20, 3);
    const c = project(cam, size, cam.center)!;
    expect(c.x).toBeCloseTo(400, 6);
    expect(c.y).toBeCloseTo(250, 6);
    const p = faceCentre(volume, { axis: 0, side: 1 });
    const s = project(cam, size, p)!;
    const r = rayThrough(cam, size, s.x, s.y);
    const t = Math.hypot(p[0] - r.origin[0], p[1] - r.origin[1], p[2] - r.origin[2]);
    for (let a = 0; a < 3; a++) expect(r.origin[a] + t * r.dir[a]).toBeCloseTo(p[a], 6);
    expect(project({ ...cam, center: [2 * cam.eye[0] - cam.center[0], 2 * cam.eye[1] - cam.center[1], 2 * cam.eye[2] - cam.center[2]] }, size, cam.center)).toBeNull();
  });

  it("picks the handle under the pointer, the nearer of two drawn together, none far from all", () => {
    const cam = orbitCamera(volume, 60, 25, 3); // from +x, +z and above
    const at = (f: { axis: 0 | 1 | 2; side: 0 | 1 }) => project(cam, size, faceCentre(volume, f))!;
    const right = at({ axis: 0, side: 1 });
    expect(pickFace(volume, cam, size, right.x + 5, right.y - 5)).toEqual({ axis: 0, side: 1 });
    expect(pickFace(volume, cam, size, 2, 2)).toBeNull();
    // Head on along z, the near (+z) and far (-z) handles are both at the centre: the near one.
    const front = orbitCamera(volume, 0, 0, 3);
    expect(pickFace(volume, front, size, 400, 250)).toEqual({ axis: 2, side: 1 });
  });

  it("drags a face to where the pointer's ray passes nearest its axis", () => {
    const cam = orbitCamera(volume, 20, 15, 3);
    const through = faceCentre(volume, { axis: 0, side: 1 });
    const target: [number, number, number] = [20, through[1], through[2]];
    const s = project(cam, size, target)!;
    expect(alongAxis(through, 0, rayThrough(cam, size, s.x, s.y))).toBeCloseTo(20, 6);
    // Looking straight down the axis, a drag cannot say where along it: none.
    expect(alongAxis(through, 2, { origin: [0, 0, 100], dir: [0, 0, -1] })).toBeNull();
  });

  it("keeps a face within the volume, snaps it to a bound when near, short of the opposite face", () => {
    const x1 = { axis: 0, side: 1 } as const, x0 = { axis: 0, side: 0 } as const;
    expect(moveFace(volume, x1, 30, volume).hi).toEqual([30, 64, 48]);
    expect(moveFace(volume, x1, 500, volume).hi[0]).toBe(64);
    expect(moveFace(volume, x1, 63.2, volume).hi[0]).toBe(64); // within 2% of the bound
    expect(moveFace(volume, x0, -5, volume).lo[0]).toBe(0);
    expect(moveFace(volume, x0, 0.9, volume).lo[0]).toBe(0);
    const half = moveFace(volume, x1, 30, volume);
    expect(moveFace(half, x0, 40, volume).lo[0]).toBeCloseTo(30 - 0.64, 9); // a gap of 1% of 64
    expect(moveFace(half, x1, -10, volume).hi[0]).toBeCloseTo(0.64, 9);
    expect(volume.hi[0]).toBe(64); // the volume itself is never changed
    expect(copyBox(volume)).not.toBe(volume);
  });
});

describe("a box from elsewhere (a link)", () => {
  it("is cut to the volume, corners in order, numbers that are not finite at the volume's low side", () => {
    expect(within({ lo: [-10, 5, 60], hi: [30, 100, 10] }, volume)).toEqual({ lo: [0, 5, 10], hi: [30, 64, 48] });
    expect(within({ lo: [NaN, 0, 0], hi: [Infinity, 1, 1] }, volume)).toEqual({ lo: [0, 0, 0], hi: [0, 1, 1] });
  });
});

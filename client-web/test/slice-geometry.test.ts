import { describe, expect, it } from "vitest";
import { colourWindow, fit, inPlane, paged, toView, toVoxel, worldAt } from "../src/slice-geometry";

describe("slice geometry", () => {
  it("lays a slice out as the gateway does: the lower in-plane axis across, the higher down", () => {
    expect(inPlane(2)).toEqual([0, 1]); // axial: x across, y down
    expect(inPlane(1)).toEqual([0, 2]); // coronal: x across, z down
    expect(inPlane(0)).toEqual([1, 2]); // sagittal: y across, z down
  });

  it("fits the image at its world aspect, centred", () => {
    // 100 x 50 voxels of 1 x 4 world units: 100 wide, 200 tall in the world, so half as wide as tall.
    const r = fit(100, 50, 1, 4, 300, 300);
    expect(r.h).toBeCloseTo(300);
    expect(r.w).toBeCloseTo(150);
    expect(r.x).toBeCloseTo(75);
    expect(r.y).toBeCloseTo(0);
    // The same voxels, square: a wide image, letterboxed top and bottom.
    const square = fit(100, 50, 1, 1, 300, 300);
    expect([square.w, square.h, square.y]).toEqual([300, 150, 75]);
  });

  it("maps a voxel to the centre of its pixels and back, row 0 at the bottom", () => {
    const r = fit(10, 5, 2, 3, 400, 300); // 20 x 15 world units in 400 x 300: 20 px a world unit
    expect(r).toEqual({ x: 0, y: 0, w: 400, h: 300 });
    expect(toView(r, 10, 5, 0, 0)).toEqual([20, 270]); // a voxel is 40 x 60 pixels
    expect(toView(r, 10, 5, 9, 4)).toEqual([380, 30]);
    for (let u = 0; u < 10; u++) {
      for (let v = 0; v < 5; v++) {
        const [x, y] = toView(r, 10, 5, u, v);
        expect(toVoxel(r, 10, 5, x, y)).toEqual([u, v]);
        expect(toVoxel(r, 10, 5, x + 19.9, y - 29.9)).toEqual([u, v]); // anywhere inside the voxel
      }
    }
  });

  it("takes the nearest edge voxel outside the image", () => {
    const r = fit(10, 10, 1, 2, 400, 400); // 10 x 20 world: 200 x 400 pixels at x = 100
    expect(r.x).toBeCloseTo(100);
    expect(toVoxel(r, 10, 10, 50, 500)).toEqual([0, 0]);
    expect(toVoxel(r, 10, 10, 350, -10)).toEqual([9, 9]);
    expect(toVoxel(r, 10, 10, 100 + 200 * 0.55, 400 * 0.65)).toEqual([5, 3]);
  });

  it("pages within the volume", () => {
    expect(paged(5, 1, 10)).toBe(6);
    expect(paged(5, -1, 10)).toBe(4);
    expect(paged(9, 1, 10)).toBe(9);
    expect(paged(0, -3, 10)).toBe(0);
  });

  it("spans the window the colour map covers, as placed by window and level", () => {
    const color: [number, number, number, number][] = [[-20, 0, 0, 0], [60, 1, 0, 0], [140, 1, 1, 1]];
    expect(colourWindow(color)).toEqual([-20, 140]);
  });

  it("puts a voxel at its spacing in the world", () => {
    expect(worldAt([2, 3, 4], [0.5, 1, 2.5])).toEqual([1, 3, 10]);
  });
});

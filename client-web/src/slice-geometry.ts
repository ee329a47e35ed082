// The slice views' geometry (pure): which voxel axes a slice's image runs along, where the image
// sits in its view at its world aspect, voxels to view pixels and back, paging, and the window
// of values a colour map spans. A slice's image is the gateway's (GET /datasets/{id}/slice,
// server/gateway/slices.py): a pixel a voxel, columns along the lower of the two in-plane axes,
// rows down the higher. A view shows it turned over, the higher axis up as in the world's
// frame, so that a volume with z up (a CT) stands upright in the coronal and sagittal views.
import type { TfJson } from "./codec";

export type Axis = 0 | 1 | 2; // x, y, z: the plane across it
export type Voxel = [number, number, number];

export interface Rect {
  x: number;
  y: number;
  w: number;
  h: number;
}

// The voxel axes of a slice's columns (across) and rows (down the image, up the view).
export function inPlane(axis: Axis): [Axis, Axis] {
  return axis === 0 ? [1, 2] : axis === 1 ? [0, 2] : [0, 1];
}

// Where an image of `cols` x `rows` voxels, spaced `across` and `down` world units, is drawn in
// a view of `width` x `height` pixels: as large as fits at its world aspect, centred.
export function fit(cols: number, rows: number, across: number, down: number, width: number, height: number): Rect {
  const worldW = cols * across, worldH = rows * down;
  const scale = Math.min(width / worldW, height / worldH);
  const w = worldW * scale, h = worldH * scale;
  return { x: (width - w) / 2, y: (height - h) / 2, w, h };
}

// The view pixel (y down) at the centre of voxel column `u`, row `v` of the image drawn in `r`,
// row 0 at the bottom.
export function toView(r: Rect, cols: number, rows: number, u: number, v: number): [number, number] {
  return [r.x + ((u + 0.5) * r.w) / cols, r.y + r.h - ((v + 0.5) * r.h) / rows];
}

// The voxel column and row under view pixel (x, y), the nearest edge one outside the image.
export function toVoxel(r: Rect, cols: number, rows: number, x: number, y: number): [number, number] {
  const u = Math.floor(((x - r.x) / r.w) * cols), v = Math.floor(((r.y + r.h - y) / r.h) * rows);
  return [clampIndex(u, cols), clampIndex(v, rows)];
}

export const clampIndex = (i: number, n: number): number => Math.max(0, Math.min(n - 1, Math.round(i)));

// The plane `steps` on from `index`, of `n`, stopping at the ends.
export const paged = (index: number, steps: number, n: number): number => clampIndex(index + steps, n);

// What a slice is coloured by: a preset's colour map over a window of voxel values.
export interface Look {
  preset: string;
  window: [number, number];
}

// The values a transfer function's colour map runs between in the 3D view: where its first and
// last colour points land once the window and level have placed the preset (tfeditor.ts). The
// gateway spreads the preset's colours over the same span.
export function colourWindow(color: TfJson["color"]): [number, number] {
  return [color[0][0], color[color.length - 1][0]];
}

// A voxel's centre in world units: voxel (i, j, k) at (i*sx, j*sy, k*sz).
export const worldAt = (v: Voxel, spacing: number[]): [number, number, number] =>
  [v[0] * spacing[0], v[1] * spacing[1], v[2] * spacing[2]];

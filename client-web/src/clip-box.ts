// The clip box: six axis-aligned planes that keep what lies inside them, in world units, sent as
// SessionSettings.clip_box (all zero: none) and combined with the clip plane by the renderer.
// Turned on (or reset) it is the whole volume; each face has a handle at its centre, drawn over
// the frame, and a press on a handle (mouse or finger) drags that face along its axis, the way
// clip.ts's Alt-drag moves the plane: the orbit controls let go until the press ends. A face stops
// at the volume's bounds (and snaps to them when near) and short of the opposite face.
import * as THREE from "three";
import { add, Box, Cam, dot, frame, normalize, scale, sub, V3 } from "./camera";
import { byId, checked } from "./dom";
import type { Viewer } from "./viewer";

export type Axis = 0 | 1 | 2;
export interface Face {
  axis: Axis;
  side: 0 | 1; // 0: the face at the box's min, 1: at its max
}
export interface Ray {
  origin: V3;
  dir: V3; // unit length
}
export type Size = { width: number; height: number }; // the view, CSS pixels

const HANDLE_PX = 14; // a press this near a handle's centre takes it
const SNAP = 0.02; // a face within this fraction of the volume's extent of a bound snaps to it
const GAP = 0.01; // faces keep this fraction of the extent between them

export const FACES: Face[] = ([0, 1, 2] as Axis[]).flatMap((axis) => [{ axis, side: 0 }, { axis, side: 1 }] as Face[]);

export const copyBox = (b: Box): Box => ({ lo: [...b.lo] as V3, hi: [...b.hi] as V3 });

// The eight corners of a box.
export const corners = (b: Box): V3[] =>
  [0, 1, 2, 3, 4, 5, 6, 7].map((i) => [0, 1, 2].map((a) => ((i >> a) & 1 ? b.hi[a] : b.lo[a])) as V3);

// The centre of a face: its handle.
export function faceCentre(b: Box, f: Face): V3 {
  const p = scale(add(b.lo, b.hi), 0.5);
  p[f.axis] = f.side ? b.hi[f.axis] : b.lo[f.axis];
  return p;
}

// Where a world point is drawn in a view of `size` seen through `cam` (CSS pixels from the top
// left), and its distance in front of the eye; null behind it.
export function project(cam: Cam, size: Size, p: V3): { x: number; y: number; depth: number } | null {
  const { right, up, forward } = frame(cam);
  const d = sub(p, cam.eye), depth = dot(d, forward);
  if (depth <= 0) return null;
  const t = Math.tan((cam.fov * Math.PI) / 360) * depth, aspect = size.width / size.height;
  return { x: (0.5 + dot(d, right) / (2 * t * aspect)) * size.width, y: (0.5 - dot(d, up) / (2 * t)) * size.height, depth };
}

// The ray from the eye through the pixel (x, y).
export function rayThrough(cam: Cam, size: Size, x: number, y: number): Ray {
  const { right, up, forward } = frame(cam);
  const t = Math.tan((cam.fov * Math.PI) / 360), aspect = size.width / size.height;
  const u = (2 * x / size.width - 1) * t * aspect, v = (1 - 2 * y / size.height) * t;
  return { origin: cam.eye, dir: normalize(add(forward, add(scale(right, u), scale(up, v)))) };
}

// The face whose handle is drawn nearest the pixel (x, y), within `radius` pixels; of handles
// drawn on top of each other, the nearer the eye.
export function pickFace(b: Box, cam: Cam, size: Size, x: number, y: number, radius = HANDLE_PX): Face | null {
  let best: Face | null = null, bestD = radius, bestDepth = Infinity;
  for (const f of FACES) {
    const p = project(cam, size, faceCentre(b, f));
    if (!p) continue;
    const d = Math.hypot(p.x - x, p.y - y);
    if (d < bestD - 1 || (d < bestD + 1 && p.depth < bestDepth)) [best, bestD, bestDepth] = [f, Math.min(d, bestD), p.depth];
  }
  return best;
}

// The coordinate along `axis` of the point of the line through `through` along that axis that is
// nearest the ray; null when the ray runs along the axis (the face seen head on).
export function alongAxis(through: V3, axis: Axis, r: Ray): number | null {
  const u: V3 = [0, 0, 0];
  u[axis] = 1;
  const b = dot(u, r.dir), w = sub(through, r.origin);
  const denom = 1 - b * b; // |u| = |dir| = 1
  if (denom < 1e-6) return null;
  return through[axis] + (b * dot(r.dir, w) - dot(u, w)) / denom;
}

// The box with `face` moved to `coordinate`: within the volume, snapped to its bound when near,
// and short of the opposite face.
export function moveFace(b: Box, face: Face, coordinate: number, volume: Box): Box {
  const a = face.axis, extent = volume.hi[a] - volume.lo[a];
  let c = coordinate;
  if (Math.abs(c - volume.lo[a]) < SNAP * extent) c = volume.lo[a];
  if (Math.abs(c - volume.hi[a]) < SNAP * extent) c = volume.hi[a];
  const out = copyBox(b);
  if (face.side) out.hi[a] = Math.min(volume.hi[a], Math.max(b.lo[a] + GAP * extent, c));
  else out.lo[a] = Math.max(volume.lo[a], Math.min(b.hi[a] - GAP * extent, c));
  return out;
}

// A box cut to the volume, its faces in order: from a link, say, whose box may be anything.
export function within(b: Box, volume: Box): Box {
  const clamp = (v: number, a: number) => Math.max(volume.lo[a], Math.min(volume.hi[a], Number.isFinite(v) ? v : volume.lo[a]));
  const lo = b.lo.map(clamp) as V3, hi = b.hi.map(clamp) as V3;
  return { lo: lo.map((v, a) => Math.min(v, hi[a])) as V3, hi: lo.map((v, a) => Math.max(v, hi[a])) as V3 };
}

export class ClipBox {
  box: Box | null = null; // on: what is kept, in world units
  onChange = () => {};
  private volume: Box | null = null; // the one `box` was made in
  private drag: { face: Face; pointer: number; through: V3 } | null = null;
  private readonly marks = new THREE.Group();

  constructor(private readonly viewer: Viewer, private readonly volumeBox: () => Box | null, private readonly orbiting: () => boolean) {
    viewer.clipBox.add(this.marks);
  }

  // SessionSettings.clip_box: all zero when off.
  proto(): { min: { x: number; y: number; z: number }; max: { x: number; y: number; z: number } } {
    this.follow();
    const v = (p: V3 = [0, 0, 0]) => ({ x: p[0], y: p[1], z: p[2] });
    return { min: v(this.box?.lo), max: v(this.box?.hi) };
  }

  wire(): void {
    const toggle = byId<HTMLInputElement>("clip-box");
    toggle.addEventListener("change", () => this.set(checked("clip-box") ? this.volumeBox() : null));
    byId("clip-box-reset").addEventListener("click", () => {
      toggle.checked = true;
      this.set(this.volumeBox());
    });
    // For tests and the console: where the handles and the box's corners are on the page.
    Object.defineProperty(toggle, "handles", { get: () => (this.box ? this.onPage(FACES.map((f) => ({ ...f, at: faceCentre(this.box!, f) }))) : []) });
    Object.defineProperty(toggle, "outline", { get: () => (this.box ? this.onPage(corners(this.box).map((at) => ({ at }))) : []) });
    const view = byId("viewport");
    view.addEventListener("pointerdown", (e) => this.down(e), { capture: true });
    window.addEventListener("pointermove", (e) => this.move(e));
    for (const end of ["pointerup", "pointercancel"]) window.addEventListener(end, (e) => this.up(e as PointerEvent));
  }

  private canvas(): { rect: DOMRect; size: Size } {
    const rect = this.viewer.renderer.domElement.getBoundingClientRect();
    return { rect, size: { width: Math.max(1, rect.width), height: Math.max(1, rect.height) } };
  }

  // Points of the box where they are drawn on the page (CSS pixels), those behind the eye left out.
  private onPage<T extends { at: V3 }>(points: T[]): (Omit<T, "at"> & { x: number; y: number })[] {
    const { rect, size } = this.canvas(), cam = this.viewer.cam;
    return points.flatMap(({ at, ...rest }) => {
      const p = project(cam, size, at);
      return p ? [{ ...rest, x: rect.left + p.x, y: rect.top + p.y }] : [];
    });
  }

  private down(e: PointerEvent): void {
    this.follow();
    if (!this.box || this.drag || e.altKey || e.button !== 0) return;
    const { rect, size } = this.canvas();
    const face = pickFace(this.box, this.viewer.cam, size, e.clientX - rect.left, e.clientY - rect.top);
    if (!face) return;
    this.drag = { face, pointer: e.pointerId, through: faceCentre(this.box, face) };
    this.viewer.controls.enabled = false; // before the controls hear of the press (capture)
    this.draw();
  }

  private move(e: PointerEvent): void {
    if (!this.drag || !this.box || !this.volume || e.pointerId !== this.drag.pointer) return;
    const { rect, size } = this.canvas();
    const c = alongAxis(this.drag.through, this.drag.face.axis, rayThrough(this.viewer.cam, size, e.clientX - rect.left, e.clientY - rect.top));
    if (c === null) return;
    this.box = moveFace(this.box, this.drag.face, c, this.volume);
    this.changed();
  }

  private up(e: PointerEvent): void {
    if (!this.drag || e.pointerId !== this.drag.pointer) return;
    this.drag = null;
    this.viewer.controls.enabled = this.orbiting();
    this.draw();
  }

  // On with `box` (cut to the volume, as a link's view gives it), or off; not sent: a link's box
  // is set before the hello, which sends it.
  setBox(box: Box | null): void {
    byId<HTMLInputElement>("clip-box").checked = box !== null;
    this.place(box);
    this.draw();
  }

  private set(box: Box | null): void {
    this.place(box);
    this.changed();
  }

  private place(box: Box | null): void {
    const volume = (this.volume = this.volumeBox());
    this.box = box && volume ? within(box, volume) : null;
  }

  // A new dataset: the box starts over as its whole volume.
  private follow(): void {
    const volume = this.volumeBox();
    if (volume === this.volume) return;
    this.volume = volume;
    if (this.box) this.box = volume ? copyBox(volume) : null;
    this.draw();
  }

  private changed(): void {
    this.draw();
    this.onChange();
  }

  // The box's edges and its six handles, the dragged one highlighted.
  private draw(): void {
    for (const old of this.marks.children as (THREE.LineSegments | THREE.Points)[]) {
      old.geometry.dispose();
      (old.material as THREE.Material).dispose();
    }
    this.marks.clear();
    this.viewer.dirty = true;
    const b = this.box;
    if (!b) return;
    const size = sub(b.hi, b.lo);
    const edges = new THREE.LineSegments(new THREE.EdgesGeometry(new THREE.BoxGeometry(...size)),
      new THREE.LineBasicMaterial({ color: 0xff9f40, depthTest: false, transparent: true }));
    edges.position.set(...scale(add(b.lo, b.hi), 0.5));
    const points = new THREE.BufferGeometry().setFromPoints(FACES.map((f) => new THREE.Vector3(...faceCentre(b, f))));
    points.setAttribute("color", new THREE.Float32BufferAttribute(FACES.flatMap((f) =>
      this.drag && f.axis === this.drag.face.axis && f.side === this.drag.face.side ? [1, 0.85, 0.2] : [1, 0.62, 0.25]), 3));
    const handles = new THREE.Points(points, new THREE.PointsMaterial({ size: 10, sizeAttenuation: false, vertexColors: true, depthTest: false, transparent: true }));
    this.marks.add(edges, handles);
  }
}

// Camera maths, as the core has it (server/core/camera.h) and the gateway too (cameras.py): world
// units, voxel (i, j, k) at (i*sx, j*sy, k*sz); a camera is eye, center, up and a vertical field
// of view. No three.js here, so it is unit-tested on its own.

export type V3 = [number, number, number];

export interface Cam {
  eye: V3;
  center: V3;
  up: V3;
  fov: number; // vertical field of view, degrees
}

export interface Box {
  lo: V3;
  hi: V3;
}

export const add = (a: V3, b: V3): V3 => [a[0] + b[0], a[1] + b[1], a[2] + b[2]];
export const sub = (a: V3, b: V3): V3 => [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
export const scale = (a: V3, s: number): V3 => [a[0] * s, a[1] * s, a[2] * s];
export const dot = (a: V3, b: V3): number => a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
export const cross = (a: V3, b: V3): V3 => [
  a[1] * b[2] - a[2] * b[1],
  a[2] * b[0] - a[0] * b[2],
  a[0] * b[1] - a[1] * b[0],
];
export const length = (a: V3): number => Math.hypot(a[0], a[1], a[2]);
export const normalize = (a: V3): V3 => scale(a, 1 / length(a));

// World positions of the first and last voxel centres (the core's VolumeBox).
export function volumeBox(dims: number[], spacing: number[]): Box {
  return { lo: [0, 0, 0], hi: [0, 1, 2].map((a) => (dims[a] - 1) * spacing[a]) as V3 };
}

export const centre = (b: Box): V3 => scale(add(b.lo, b.hi), 0.5);
export const halfDiagonal = (b: Box): number => 0.5 * length(sub(b.hi, b.lo));

// The camera's own frame: right, up (orthogonal to the view) and forward, unit length.
export function frame(c: Cam): { right: V3; up: V3; forward: V3 } {
  const forward = normalize(sub(c.center, c.eye));
  const right = normalize(cross(forward, c.up));
  return { right, up: cross(right, forward), forward };
}

// Rodrigues' rotation of v about a unit axis.
export function rotate(v: V3, axis: V3, angle: number): V3 {
  const c = Math.cos(angle), s = Math.sin(angle);
  return add(add(scale(v, c), scale(cross(axis, v), s)), scale(axis, dot(axis, v) * (1 - c)));
}

// Six degrees of freedom, each in [-1, 1]: from the keyboard, the mouse or a joystick.
export interface Motion {
  forward: number; // + forward
  strafeX: number; // + right
  strafeY: number; // + up
  yaw: number; // + turn right
  pitch: number; // + nose up
  roll: number; // + clockwise
}

export const still = (): Motion => ({ forward: 0, strafeX: 0, strafeY: 0, yaw: 0, pitch: 0, roll: 0 });

export const isStill = (m: Motion): boolean =>
  !(m.forward || m.strafeX || m.strafeY || m.yaw || m.pitch || m.roll);

// The camera after `dt` seconds of a motion in its own frame: turning at up to `turnRate`
// radians a second, moving at `speed` world units a second; the centre moves with the eye, at
// the same distance in front of it (as the gateway's cameras.fly).
export function fly(c: Cam, m: Motion, dt: number, speed: number, turnRate = Math.PI / 2): Cam {
  let { right, up, forward } = frame(c);
  const turn = turnRate * dt;
  if (m.yaw) {
    forward = rotate(forward, up, -m.yaw * turn);
    right = rotate(right, up, -m.yaw * turn);
  }
  if (m.pitch) {
    forward = rotate(forward, right, m.pitch * turn);
    up = rotate(up, right, m.pitch * turn);
  }
  if (m.roll) {
    up = rotate(up, forward, m.roll * turn);
    right = rotate(right, forward, m.roll * turn);
  }
  const move = add(add(scale(right, m.strafeX), scale(up, m.strafeY)), scale(forward, m.forward));
  const eye = add(c.eye, scale(move, speed * dt));
  const distance = length(sub(c.center, c.eye));
  return { eye, center: add(eye, scale(normalize(forward), distance)), up: normalize(up), fov: c.fov };
}

// NaN, infinite and degenerate cameras are never sent (the gateway would refuse them anyway).
export function valid(c: Cam): boolean {
  const all = [...c.eye, ...c.center, ...c.up, c.fov];
  if (!all.every(Number.isFinite)) return false;
  const f = sub(c.center, c.eye);
  return length(f) > 0 && length(cross(f, c.up)) > 1e-6 * length(f) * length(c.up) &&
    c.fov > 0 && c.fov < 180;
}

// Anatomical orientation (server/ingest/FORMAT.md): a code such as "RAS" or "LPS" names where
// +x, +y and +z of the volume point in the patient, one letter of R/L, A/P, S/I each. Without a
// code the volume's own axes stand in, as the core's orbit has them: the front (azimuth 0) is +Z,
// up is +Y, and azimuth 90 is +X.
export type StandardView = "anterior" | "posterior" | "left" | "right" | "superior" | "inferior";
export const STANDARD_VIEWS: StandardView[] = ["anterior", "posterior", "left", "right", "superior", "inferior"];
const OPPOSITE: Record<string, string> = { R: "L", L: "R", A: "P", P: "A", S: "I", I: "S" };
const UNORIENTED: Record<string, V3> = {
  A: [0, 0, 1], P: [0, 0, -1], L: [1, 0, 0], R: [-1, 0, 0], S: [0, 1, 0], I: [0, -1, 0],
};
const LETTER: Record<StandardView, string> = {
  anterior: "A", posterior: "P", left: "L", right: "R", superior: "S", inferior: "I",
};

// A code the gateway may send, checked: three letters, one of each pair.
export function isOrientation(code: unknown): code is string {
  if (typeof code !== "string" || code.length !== 3) return false;
  const pairs = [...code].map((c) => ["LR", "PA", "IS"].findIndex((p) => p.includes(c)));
  return [0, 1, 2].every((p) => pairs.includes(p));
}

// The unit vector of the volume frame towards the anatomical direction `letter` (one of LRAPSI).
export function toward(code: string | null, letter: string): V3 {
  if (!isOrientation(code)) return UNORIENTED[letter];
  const v: V3 = [0, 0, 0];
  for (let axis = 0; axis < 3; axis++) {
    if (code[axis] === letter) v[axis] = 1;
    if (code[axis] === OPPOSITE[letter]) v[axis] = -1;
  }
  return v;
}

// What the ends of the axes are called: +x, -x, +y, -y, +z, -z, as letters or as "+X", "−X"...
export function axisLabels(code: string | null): string[] {
  if (!isOrientation(code)) return ["+X", "−X", "+Y", "−Y", "+Z", "−Z"];
  return [...code].flatMap((c) => [c, OPPOSITE[c]]);
}

// The name of the side a standard view looks from: its letter, or the volume axis standing in.
export function viewLabel(code: string | null, view: StandardView): string {
  if (isOrientation(code)) return LETTER[view];
  const v = UNORIENTED[LETTER[view]], axis = v.findIndex((x) => x !== 0);
  return `${v[axis] > 0 ? "+" : "−"}${"XYZ"[axis]}`;
}

// A standard view, as 3D Slicer's: from that side of the box centre at `distance`, looking at the
// centre, superior up (anterior up for the superior and inferior views).
export function standardView(box: Box, code: string | null, view: StandardView, distance: number, fov: number): Cam {
  const side = toward(code, LETTER[view]);
  const up = toward(code, view === "superior" || view === "inferior" ? "A" : "S");
  const c = centre(box);
  return { eye: add(c, scale(side, distance)), center: c, up, fov };
}

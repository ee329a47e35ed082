// Flight paths: keyframes with times, the camera at any time between them (as the gateway plays
// them: cubic Hermite positions with tangents from the neighbours, slerped orientation), and a
// recorder of the user's own flight.
import { add, Cam, frame, length, normalize, scale, sub, V3 } from "./camera";

export interface Keyframe {
  t: number; // seconds from the start
  camera: Cam;
}

type Quat = [number, number, number, number]; // w, x, y, z

// Orientation of the camera frame [right, up, back] as a unit quaternion.
function quaternion(c: Cam): Quat {
  const { right: r, up: u, forward: f } = frame(c);
  const b: V3 = scale(f, -1);
  const m = [[r[0], u[0], b[0]], [r[1], u[1], b[1]], [r[2], u[2], b[2]]];
  const t = m[0][0] + m[1][1] + m[2][2];
  let q: Quat;
  if (t > 0) {
    const s = Math.sqrt(t + 1) * 2;
    q = [0.25 * s, (m[2][1] - m[1][2]) / s, (m[0][2] - m[2][0]) / s, (m[1][0] - m[0][1]) / s];
  } else {
    const i = m[0][0] >= m[1][1] && m[0][0] >= m[2][2] ? 0 : m[1][1] >= m[2][2] ? 1 : 2;
    const j = (i + 1) % 3, k = (i + 2) % 3;
    const s = Math.sqrt(1 + m[i][i] - m[j][j] - m[k][k]) * 2;
    q = [0, 0, 0, 0];
    q[0] = (m[k][j] - m[j][k]) / s;
    q[1 + i] = 0.25 * s;
    q[1 + j] = (m[j][i] + m[i][j]) / s;
    q[1 + k] = (m[k][i] + m[i][k]) / s;
  }
  const n = Math.hypot(...q);
  return q.map((x) => x / n) as Quat;
}

function slerp(a: Quat, b: Quat, u: number): Quat {
  let d = a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3];
  if (d < 0) {
    b = b.map((x) => -x) as Quat;
    d = -d;
  }
  let wa: number, wb: number;
  if (d > 0.9995) {
    wa = 1 - u;
    wb = u;
  } else {
    const th = Math.acos(d);
    wa = Math.sin((1 - u) * th) / Math.sin(th);
    wb = Math.sin(u * th) / Math.sin(th);
  }
  const q = a.map((x, i) => wa * x + wb * b[i]) as Quat;
  const n = Math.hypot(...q);
  return q.map((x) => x / n) as Quat;
}

// Columns right, up, back of the rotation q.
function axes(q: Quat): { up: V3; back: V3 } {
  const [w, x, y, z] = q;
  return {
    up: [2 * (x * y - z * w), 1 - 2 * (x * x + z * z), 2 * (y * z + x * w)],
    back: [2 * (x * z + y * w), 2 * (y * z - x * w), 1 - 2 * (x * x + y * y)],
  };
}

export function duration(path: Keyframe[]): number {
  return path.length ? path[path.length - 1].t : 0;
}

export function cameraAt(path: Keyframe[], t: number): Cam {
  const n = path.length;
  if (n === 1 || t <= path[0].t) return path[0].camera;
  if (t >= path[n - 1].t) return path[n - 1].camera;
  let i = 0;
  while (path[i + 1].t <= t) i++;
  const a = path[i], b = path[i + 1];
  const h = b.t - a.t, u = (t - a.t) / h;
  const tangent = (j: number, value: (k: Keyframe) => V3): V3 => {
    const lo = Math.max(j - 1, 0), hi = Math.min(j + 1, n - 1);
    const dt = path[hi].t - path[lo].t;
    return dt > 0 ? scale(sub(value(path[hi]), value(path[lo])), 1 / dt) : [0, 0, 0];
  };
  const hermite = (value: (k: Keyframe) => V3): V3 => {
    const m0 = scale(tangent(i, value), h), m1 = scale(tangent(i + 1, value), h);
    const u2 = u * u, u3 = u2 * u;
    return add(add(scale(value(a), 2 * u3 - 3 * u2 + 1), scale(m0, u3 - 2 * u2 + u)),
               add(scale(value(b), -2 * u3 + 3 * u2), scale(m1, u3 - u2)));
  };
  const eye = hermite((k) => k.camera.eye);
  const dist = (k: Keyframe) => length(sub(k.camera.center, k.camera.eye));
  const d = Math.max(1e-6, hermite((k) => [dist(k), 0, 0])[0]);
  const { up, back } = axes(slerp(quaternion(a.camera), quaternion(b.camera), u));
  return { eye, center: sub(eye, scale(normalize(back), d)), up: normalize(up),
           fov: a.camera.fov + u * (b.camera.fov - a.camera.fov) };
}

// Records the camera as the user flies: a keyframe whenever it changed, at most `hz` a second.
export class Recorder {
  readonly keyframes: Keyframe[] = [];
  private start = 0;
  private last = -Infinity;

  constructor(private readonly hz = 10) {}

  begin(now: number, camera: Cam): void {
    this.keyframes.length = 0;
    this.start = now;
    this.last = -Infinity;
    this.add(now, camera, true);
  }

  add(now: number, camera: Cam, force = false): void {
    const t = (now - this.start) / 1000;
    if (!force && t - this.last < 1 / this.hz) return;
    const prev = this.keyframes[this.keyframes.length - 1];
    if (prev && t <= prev.t) return;
    this.keyframes.push({ t, camera: structuredClone(camera) });
    this.last = t;
  }

  end(now: number, camera: Cam): Keyframe[] {
    this.add(now, camera, true);
    return this.keyframes.slice();
  }
}


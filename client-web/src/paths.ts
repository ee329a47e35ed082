// Flight paths on the client: keyframes with times, and a recorder of the user's own flight. The
// gateway plays paths (server/gateway/cameras.py interpolates them); the client only records.
import type { Cam } from "./camera";

export interface Keyframe {
  t: number; // seconds from the start
  camera: Cam;
}

// Records the camera as the user flies: a keyframe at most `hz` times a second, times increasing.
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

// Frames on screen: decoded in order, and only ever newer than the one shown (a frame decoded late
// never replaces a newer one), each drawn with the camera it was rendered from. Its figures go to
// the HUD, and the first draw after it gives the camera-to-photon sample.
import type { Cam } from "./camera";
import { cameraFromProto } from "./codec";
import { ImageFormat } from "./gen/rendasunder/v1/render_pb";
import type { Frame } from "./gen/rendasunder/v1/session_pb";
import type { Hud, Tint } from "./hud";
import type { Viewer } from "./viewer";

// Per frame on screen: camera sent to frame drawn (input to photon), decode and draw times.
export interface Sample {
  latencyMs: number;
  decodeMs: number;
  drawMs: number;
  bytes: number;
}

export interface FrameParts {
  viewer: Viewer;
  hud: Hud;
  tint: Tint;
  shown: (f: Frame, camera: Cam) => void; // a frame is on screen, showing `camera`
  toast: (message: string) => void;
}

export class Frames {
  last: Frame | null = null;
  readonly samples: Sample[] = [];
  private shownSequence = 0n;
  private decoding = Promise.resolve();
  private undrawn: { clientTimeMs: number; decodeMs: number; bytes: number } | null = null; // shown, not drawn yet

  constructor(private readonly parts: FrameParts) {}

  receive(f: Frame): void {
    this.decoding = this.decoding.then(() => this.show(f)).catch((e) => this.parts.toast(String(e)));
  }

  // A new session (after a reconnect) numbers its frames from 1 again.
  restart(): void {
    this.decoding = this.decoding.then(() => {
      this.shownSequence = 0n;
    });
  }

  // The view was drawn between `start` and `end`: the sample of the frame that draw first showed.
  drawn(start: number, end: number): void {
    const u = this.undrawn;
    if (!u) return;
    this.samples.push({ latencyMs: end - u.clientTimeMs, decodeMs: u.decodeMs, drawMs: end - start, bytes: u.bytes });
    if (this.samples.length > 5000) this.samples.splice(0, 1000);
    this.undrawn = null;
  }

  private async show(f: Frame): Promise<void> {
    if (f.sequence <= this.shownSequence) return;
    const t0 = performance.now();
    const type = f.format === ImageFormat.PNG ? "image/png" : "image/jpeg";
    // WebGL ignores a texture's flipY for ImageBitmaps: flip while decoding (rows go top down).
    const bitmap = await createImageBitmap(new Blob([f.image as BlobPart], { type }), { imageOrientation: "flipY" });
    if (f.sequence <= this.shownSequence) return bitmap.close();
    this.shownSequence = f.sequence;
    const { viewer, hud, tint } = this.parts;
    const camera = f.camera ? cameraFromProto(f.camera) : viewer.cam;
    viewer.showFrame(bitmap, camera);
    this.parts.shown(f, camera);
    this.last = f;
    if (f.cameraSequence) this.undrawn = { clientTimeMs: f.clientTimeMs, decodeMs: performance.now() - t0, bytes: f.image.length };
    tint.draw(f);
    const end = performance.now();
    hud.frame(f, end - t0, end);
  }
}

// The clip plane: facing the camera when turned on (or on "⟂ view"), cutting away the near side,
// at a depth from the volume's centre in half diagonals: the slider's -100..100, or Alt-drag on
// the view (two pixels up per step towards the viewer).
import { Box, Cam, centre, dot, halfDiagonal, length, sub, V3 } from "./camera";
import { byId, checked, numberIn } from "./dom";
import type { Viewer } from "./viewer";

// The unit normal of a plane facing the camera: the near side is cut away.
export function facing(c: Cam): V3 {
  const f = sub(c.center, c.eye), n = length(f);
  return [-f[0] / n, -f[1] / n, -f[2] / n];
}

// The plane's offset (it keeps dot(normal, p) <= offset) at `depth` half diagonals from the centre.
export const clipOffset = (normal: V3, box: Box, depth: number): number =>
  dot(normal, centre(box)) + depth * halfDiagonal(box);

// The slider's value after an Alt-drag `up` pixels upwards from `start`.
export const draggedDepth = (start: number, up: number): number => Math.round(Math.max(-100, Math.min(100, start + up / 2)));

export class Clip {
  normal: V3 | null = null;
  onChange = () => {};
  private drag: { y: number; depth: number } | null = null;

  constructor(private readonly viewer: Viewer, private readonly box: () => Box | null, private readonly orbiting: () => boolean) {}

  // The plane as SessionSettings.clip has it: a zero normal is none.
  proto(): { normal: { x: number; y: number; z: number }; offset: number } {
    const n = this.normal ?? [0, 0, 0];
    return { normal: { x: n[0], y: n[1], z: n[2] }, offset: this.offset() };
  }

  wire(): void {
    byId("clip").addEventListener("change", () => this.update());
    byId("clip-depth").addEventListener("input", () => this.update());
    byId("clip-face").addEventListener("click", () => {
      byId<HTMLInputElement>("clip").checked = true;
      this.update(true);
    });
    byId("viewport").addEventListener("pointerdown", (e) => {
      if (!e.altKey || !this.normal) return;
      this.drag = { y: e.clientY, depth: numberIn("clip-depth") };
      this.viewer.controls.enabled = false;
    }, { capture: true });
    window.addEventListener("pointermove", (e) => {
      if (!this.drag) return;
      byId<HTMLInputElement>("clip-depth").value = String(draggedDepth(this.drag.depth, this.drag.y - e.clientY));
      this.update();
    });
    window.addEventListener("pointerup", () => {
      if (!this.drag) return;
      this.drag = null;
      this.viewer.controls.enabled = this.orbiting();
    });
  }

  private offset(): number {
    const box = this.box();
    return box && this.normal ? clipOffset(this.normal, box, numberIn("clip-depth") / 100) : 0;
  }

  private update(face = false): void {
    const box = this.box();
    if (!box) return;
    const on = checked("clip");
    if (on && (face || !this.normal)) this.normal = facing(this.viewer.cam);
    if (!on) this.normal = null;
    this.viewer.setClip(this.normal, this.offset(), box);
    this.onChange();
  }
}

// The transfer-function editor: a piecewise-linear opacity curve over the dataset's value
// histogram (log scale), points dragged, added (double-click) and removed (right-click); a colour
// map from the presets, placed over the value range by window and level.
import type { TfJson } from "./codec";

type Colors = [number, number, number, number][];

export interface TfState {
  opacity: [number, number][];
  preset: string;
  window: number; // fraction of the value range the colour map spans, (0, 1]
  level: number; // its centre, fraction of the value range
}

export class TfEditor {
  state: TfState = { opacity: [], preset: "grayscale", window: 1, level: 0.5 };
  private histogram: number[] = [];
  private valueMax = 255;
  private colors: Record<string, Colors> = {};
  private dragging = -1;
  onChange = () => {};

  constructor(private readonly canvas: HTMLCanvasElement) {}

  wire(): void {
    const canvas = this.canvas;
    canvas.addEventListener("mousedown", (e) => this.down(e));
    window.addEventListener("mousemove", (e) => this.move(e));
    window.addEventListener("mouseup", () => (this.dragging = -1));
    canvas.addEventListener("dblclick", (e) => this.add(e));
    canvas.addEventListener("contextmenu", (e) => this.remove(e));
  }

  setData(histogram: number[], valueMax: number, presets: Record<string, TfJson>): void {
    this.histogram = histogram;
    this.valueMax = valueMax;
    this.colors = Object.fromEntries(Object.entries(presets).map(([k, v]) => [k, v.color]));
    this.draw();
  }

  load(state: TfState): void {
    this.state = structuredClone(state);
    this.draw();
    this.onChange();
  }

  // The CLI's JSON form: the curve, and the preset's colours squeezed into the window.
  json(): TfJson {
    const base = this.colors[this.state.preset] ?? [[0, 0, 0, 0], [this.valueMax, 1, 1, 1]];
    const lo = (this.state.level - this.state.window / 2) * this.valueMax;
    const span = this.state.window * this.valueMax;
    const color = base.map(([v, r, g, b]) => [lo + (v / this.valueMax) * span, r, g, b] as [number, number, number, number]);
    return { opacity: this.state.opacity.map(([v, a]) => [v, a] as [number, number]), color };
  }

  private toCanvas([v, a]: [number, number]): [number, number] {
    return [(v / this.valueMax) * this.canvas.width, (1 - a) * this.canvas.height];
  }

  private fromEvent(e: MouseEvent): [number, number] {
    const r = this.canvas.getBoundingClientRect();
    const x = ((e.clientX - r.left) / r.width) * this.canvas.width;
    const y = ((e.clientY - r.top) / r.height) * this.canvas.height;
    const v = Math.max(0, Math.min(this.valueMax, (x / this.canvas.width) * this.valueMax));
    const a = Math.max(0, Math.min(1, 1 - y / this.canvas.height));
    return [v, a];
  }

  private nearest(e: MouseEvent): number {
    const r = this.canvas.getBoundingClientRect();
    const x = ((e.clientX - r.left) / r.width) * this.canvas.width;
    const y = ((e.clientY - r.top) / r.height) * this.canvas.height;
    let best = -1, bestD = 8;
    this.state.opacity.forEach((p, i) => {
      const [px, py] = this.toCanvas(p);
      const d = Math.hypot(px - x, py - y);
      if (d < bestD) [best, bestD] = [i, d];
    });
    return best;
  }

  private down(e: MouseEvent): void {
    if (e.button === 0) this.dragging = this.nearest(e);
  }

  private move(e: MouseEvent): void {
    if (this.dragging < 0) return;
    const pts = this.state.opacity;
    const [v, a] = this.fromEvent(e);
    const lo = this.dragging > 0 ? pts[this.dragging - 1][0] : 0;
    const hi = this.dragging < pts.length - 1 ? pts[this.dragging + 1][0] : this.valueMax;
    pts[this.dragging] = [Math.max(lo, Math.min(hi, v)), a]; // points keep their order
    this.changed();
  }

  private add(e: MouseEvent): void {
    const p = this.fromEvent(e);
    this.state.opacity.push(p);
    this.state.opacity.sort((a, b) => a[0] - b[0]);
    this.changed();
  }

  private remove(e: MouseEvent): void {
    e.preventDefault();
    const i = this.nearest(e);
    if (i >= 0 && this.state.opacity.length > 2) {
      this.state.opacity.splice(i, 1);
      this.changed();
    }
  }

  private changed(): void {
    this.draw();
    this.onChange();
  }

  draw(): void {
    const g = this.canvas.getContext("2d");
    if (!g) return;
    const { width: w, height: h } = this.canvas;
    g.clearRect(0, 0, w, h);
    // The colour map along the bottom.
    const grad = g.createLinearGradient(0, 0, w, 0);
    for (const [v, r, gg, b] of this.json().color) {
      const x = Math.max(0, Math.min(1, v / this.valueMax));
      grad.addColorStop(x, `rgb(${r * 255},${gg * 255},${b * 255})`);
    }
    g.fillStyle = grad;
    g.fillRect(0, h - 8, w, 8);
    // Histogram, log scale.
    const max = Math.log1p(Math.max(1, ...this.histogram));
    g.fillStyle = "#3a4350";
    const bw = w / Math.max(1, this.histogram.length);
    this.histogram.forEach((c, i) => {
      const bh = (Math.log1p(c) / max) * (h - 10);
      g.fillRect(i * bw, h - 8 - bh, Math.ceil(bw), bh);
    });
    // Opacity curve.
    g.strokeStyle = "#e8c547";
    g.lineWidth = 1.5;
    g.beginPath();
    this.state.opacity.forEach((p, i) => {
      const [x, y] = this.toCanvas(p);
      if (i) g.lineTo(x, y);
      else g.moveTo(x, y);
    });
    g.stroke();
    g.fillStyle = "#fff";
    for (const p of this.state.opacity) {
      const [x, y] = this.toCanvas(p);
      g.fillRect(x - 3, y - 3, 6, 6);
    }
  }
}

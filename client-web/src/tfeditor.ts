// The transfer-function editor: a piecewise-linear opacity curve over the dataset's value
// histogram (log scale), points dragged, added (double-click) and removed (right-click); a colour
// map from the presets, placed over the value range by window and level. The curve's editing is
// CurveEditor's, which the gradient-opacity curve shares (gradient-editor.ts): pointer events, so
// a finger drags a point as the mouse does.
import type { TfJson } from "./codec";

type Colors = [number, number, number, number][];
export type Point = [number, number]; // [x, y]: y in [0, 1]

export interface TfState {
  opacity: Point[];
  preset: string;
  window: number; // fraction of the value range the colour map spans, (0, 1]
  level: number; // its centre, fraction of the value range
}

// How near (canvas pixels) a press must be to take a point: a finger is wider than a mouse.
const GRAB = { mouse: 8, touch: 18 };

// The point at `i` dragged to `p`: x kept between its neighbours' (points keep their order) and
// within [0, xMax], y within [0, 1]. A new array; `points` is unchanged.
export function dragPoint(points: Point[], i: number, p: Point, xMax: number): Point[] {
  const lo = i > 0 ? points[i - 1][0] : 0;
  const hi = i < points.length - 1 ? points[i + 1][0] : xMax;
  const out = points.map(([x, y]) => [x, y] as Point);
  out[i] = [Math.max(lo, Math.min(hi, p[0])), Math.max(0, Math.min(1, p[1]))];
  return out;
}

// The index of the point whose canvas position is nearest (x, y) within `radius`, or -1.
export function nearestPoint(canvasPoints: Point[], x: number, y: number, radius: number): number {
  let best = -1, bestD = radius;
  canvasPoints.forEach(([px, py], i) => {
    const d = Math.hypot(px - x, py - y);
    if (d < bestD) [best, bestD] = [i, d];
  });
  return best;
}

// A curve of points over [0, xMax] x [0, 1] drawn over a histogram (log scale) on a canvas.
export abstract class CurveEditor {
  protected histogram: number[] = [];
  protected xMax = 255;
  private dragging = -1;
  private pointer = -1;
  onChange = () => {};

  constructor(protected readonly canvas: HTMLCanvasElement) {}

  protected abstract get points(): Point[];
  protected abstract set points(p: Point[]);

  wire(): void {
    const canvas = this.canvas;
    canvas.style.touchAction = "none"; // a finger's drag moves a point; it neither scrolls nor zooms
    canvas.addEventListener("pointerdown", (e) => this.down(e));
    canvas.addEventListener("pointermove", (e) => this.move(e));
    for (const end of ["pointerup", "pointercancel"]) canvas.addEventListener(end, (e) => this.up(e as PointerEvent));
    canvas.addEventListener("dblclick", (e) => this.add(e));
    canvas.addEventListener("contextmenu", (e) => this.remove(e));
  }

  protected toCanvas([v, a]: Point): Point {
    return [(v / this.xMax) * this.canvas.width, (1 - a) * this.canvas.height];
  }

  private canvasXY(e: MouseEvent): Point {
    const r = this.canvas.getBoundingClientRect();
    return [((e.clientX - r.left) / r.width) * this.canvas.width, ((e.clientY - r.top) / r.height) * this.canvas.height];
  }

  private fromEvent(e: MouseEvent): Point {
    const [x, y] = this.canvasXY(e);
    return [Math.max(0, Math.min(this.xMax, (x / this.canvas.width) * this.xMax)), Math.max(0, Math.min(1, 1 - y / this.canvas.height))];
  }

  private nearest(e: MouseEvent, radius = GRAB.mouse): number {
    const [x, y] = this.canvasXY(e);
    return nearestPoint(this.points.map((p) => this.toCanvas(p)), x, y, radius);
  }

  private down(e: PointerEvent): void {
    if (e.button !== 0 || this.dragging >= 0) return;
    this.dragging = this.nearest(e, e.pointerType === "touch" ? GRAB.touch : GRAB.mouse);
    if (this.dragging < 0) return;
    this.pointer = e.pointerId;
    this.canvas.setPointerCapture?.(e.pointerId); // the drag goes on outside the canvas
    e.preventDefault();
  }

  private move(e: PointerEvent): void {
    if (this.dragging < 0 || e.pointerId !== this.pointer) return;
    this.points = dragPoint(this.points, this.dragging, this.fromEvent(e), this.xMax);
    this.changed();
  }

  private up(e: PointerEvent): void {
    if (e.pointerId === this.pointer) this.dragging = this.pointer = -1;
  }

  private add(e: MouseEvent): void {
    this.points = [...this.points, this.fromEvent(e)].sort((a, b) => a[0] - b[0]);
    this.changed();
  }

  private remove(e: MouseEvent): void {
    e.preventDefault();
    const i = this.nearest(e);
    if (i >= 0 && this.points.length > 2) {
      this.points = this.points.filter((_, j) => j !== i);
      this.changed();
    }
  }

  protected changed(): void {
    this.draw();
    this.onChange();
  }

  // What is drawn under the histogram (the colour map's bar), `bar` pixels high at the bottom.
  protected background(_g: CanvasRenderingContext2D): number {
    return 0;
  }

  draw(): void {
    const g = this.canvas.getContext("2d");
    if (!g) return;
    const { width: w, height: h } = this.canvas;
    g.clearRect(0, 0, w, h);
    const bar = this.background(g);
    // Histogram, log scale.
    const max = Math.log1p(Math.max(1, ...this.histogram));
    g.fillStyle = "#3a4350";
    const bw = w / Math.max(1, this.histogram.length);
    this.histogram.forEach((c, i) => {
      const bh = (Math.log1p(c) / max) * (h - bar - 2);
      g.fillRect(i * bw, h - bar - bh, Math.ceil(bw), bh);
    });
    // The curve.
    g.strokeStyle = "#e8c547";
    g.lineWidth = 1.5;
    g.beginPath();
    this.points.forEach((p, i) => {
      const [x, y] = this.toCanvas(p);
      if (i) g.lineTo(x, y);
      else g.moveTo(x, y);
    });
    g.stroke();
    g.fillStyle = "#fff";
    for (const p of this.points) {
      const [x, y] = this.toCanvas(p);
      g.fillRect(x - 3, y - 3, 6, 6);
    }
  }
}

export class TfEditor extends CurveEditor {
  state: TfState = { opacity: [], preset: "grayscale", window: 1, level: 0.5 };
  private colors: Record<string, Colors> = {};

  protected get points(): Point[] {
    return this.state.opacity;
  }

  protected set points(p: Point[]) {
    this.state.opacity = p;
  }

  setData(histogram: number[], valueMax: number, presets: Record<string, TfJson>): void {
    this.histogram = histogram;
    this.xMax = valueMax;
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
    const base = this.colors[this.state.preset] ?? [[0, 0, 0, 0], [this.xMax, 1, 1, 1]];
    const lo = (this.state.level - this.state.window / 2) * this.xMax;
    const span = this.state.window * this.xMax;
    const color = base.map(([v, r, g, b]) => [lo + (v / this.xMax) * span, r, g, b] as [number, number, number, number]);
    return { opacity: this.state.opacity.map(([v, a]) => [v, a] as Point), color };
  }

  // The colour map along the bottom.
  protected background(g: CanvasRenderingContext2D): number {
    const { width: w, height: h } = this.canvas;
    const grad = g.createLinearGradient(0, 0, w, 0);
    for (const [v, r, gg, b] of this.json().color) {
      const x = Math.max(0, Math.min(1, v / this.xMax));
      grad.addColorStop(x, `rgb(${r * 255},${gg * 255},${b * 255})`);
    }
    g.fillStyle = grad;
    g.fillRect(0, h - 8, w, 8);
    return 8;
  }
}

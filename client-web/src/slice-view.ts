// The three slice views (MPR): the dataset's z, y and x planes (axial, coronal and sagittal in
// its voxel order), from the gateway (GET /datasets/{id}/slice) at native resolution, drawn at
// their world aspect in the transfer function's colour map and window, with a crosshair shared by
// the three and the 3D view: a click or a drag in a slice moves it, the wheel pages the slice.
// Each view has at most one image request out; a newer wish waits for it and replaces older ones.
import { token } from "./api";
import type { DatasetInfo } from "./api";
import { volumeBox } from "./camera";
import { element } from "./dom";
import { type Axis, clampIndex, fit, inPlane, type Look, paged, type Rect, toView, toVoxel, type Voxel, worldAt } from "./slice-geometry";
import { crosshairMarks, PLANE_COLOURS, replaceMarks } from "./slice-marks";
import type { Viewer } from "./viewer";

export interface SliceSources {
  dataset(): DatasetInfo | null; // the session's
  look(): Look; // the transfer function panel's
  planes(): boolean; // the slice planes' outlines in the 3D view too
  toast(message: string): void;
}

const NAMES: Record<Axis, string> = { 0: "sagittal", 1: "coronal", 2: "axial" };
const RETRY_MS = 300; // after the gateway says it is busy

// One view: its canvas, the image shown on it and the one request it has out.
class SliceView {
  readonly element = element("div", "", "slice-view");
  readonly canvas = document.createElement("canvas");
  private readonly label = element("span", "", "slice-label");
  private image: ImageBitmap | null = null;
  private shown = ""; // the URL of the image shown, or of the last that failed
  private wanted = "";
  private loading = false;
  private lastError = ""; // said once, not on every plane a drag asks for
  rect: Rect = { x: 0, y: 0, w: 1, h: 1 }; // the image's place, in CSS pixels
  dirty = true;

  constructor(readonly axis: Axis, private readonly toast: (m: string) => void) {
    this.element.dataset.axis = "xyz"[axis];
    this.label.style.color = PLANE_COLOURS[axis];
    this.element.append(this.canvas, this.label);
  }

  // Another dataset: the old one's plane is not drawn in the new one's place.
  clear(): void {
    this.image?.close();
    this.image = null;
    delete this.element.dataset.shown;
    this.dirty = true;
  }

  want(url: string): void {
    this.wanted = url;
    if (!this.loading && url !== this.shown) void this.load();
  }

  private async load(): Promise<void> {
    const url = this.wanted;
    this.loading = true;
    let retry = false;
    try {
      const r = await fetch(url, { headers: token ? { Authorization: `Bearer ${token}` } : {} });
      if (r.ok) {
        const image = await createImageBitmap(await r.blob());
        this.image?.close();
        this.image = image;
        // The plane on screen, beside data-index, the plane wanted (the browser test reads both).
        this.element.dataset.shown = new URL(url, location.href).searchParams.get("index") ?? "";
        this.lastError = "";
        this.dirty = true;
      } else if (r.status === 503) {
        retry = true;
      } else {
        const e = await r.json().catch(() => null);
        this.failed(e?.error?.message ?? `${r.status} ${r.statusText}`);
      }
    } catch (e) {
      this.failed((e as Error).message);
    }
    if (!retry) this.shown = url;
    this.loading = false;
    if (this.wanted !== this.shown) setTimeout(() => this.want(this.wanted), retry ? RETRY_MS : 0);
  }

  private failed(message: string): void {
    if (message !== this.lastError) this.toast(`${NAMES[this.axis]} slice: ${message}`);
    this.lastError = message;
  }

  // The image and the crosshair through `point`, sized to the view; the label says the plane.
  draw(d: DatasetInfo, point: Voxel): void {
    this.dirty = false;
    const [u, v] = inPlane(this.axis);
    const ratio = window.devicePixelRatio || 1;
    const width = this.element.clientWidth, height = this.element.clientHeight;
    this.canvas.width = Math.max(1, Math.round(width * ratio));
    this.canvas.height = Math.max(1, Math.round(height * ratio));
    this.rect = fit(d.dims[u], d.dims[v], d.spacing[u], d.spacing[v], width, height);
    this.element.dataset.index = String(point[this.axis]);
    this.element.dataset.cross = `${point[u]},${point[v]}`;
    this.label.textContent = `${NAMES[this.axis]} · ${"xyz"[this.axis]} ${point[this.axis]}/${d.dims[this.axis] - 1}`;
    const g = this.canvas.getContext("2d");
    if (!g) return;
    g.setTransform(ratio, 0, 0, ratio, 0, 0);
    g.clearRect(0, 0, width, height);
    const r = this.rect;
    if (this.image) {
      g.imageSmoothingEnabled = false; // a voxel stays a sharp square
      g.save();
      g.translate(0, r.y + r.h);
      g.scale(1, -1); // turned over: row 0 at the bottom (slice-geometry.ts)
      g.drawImage(this.image, r.x, 0, r.w, r.h);
      g.restore();
    }
    const [x, y] = toView(r, d.dims[u], d.dims[v], point[u], point[v]);
    g.lineWidth = 1;
    g.globalAlpha = 0.8;
    g.strokeStyle = PLANE_COLOURS[u]; // the plane across u shows here as the line at u
    g.beginPath();
    g.moveTo(x, r.y);
    g.lineTo(x, r.y + r.h);
    g.stroke();
    g.strokeStyle = PLANE_COLOURS[v];
    g.beginPath();
    g.moveTo(r.x, y);
    g.lineTo(r.x + r.w, y);
    g.stroke();
    g.globalAlpha = 1;
  }

  sized(): boolean {
    const ratio = window.devicePixelRatio || 1;
    return this.canvas.width === Math.max(1, Math.round(this.element.clientWidth * ratio)) &&
      this.canvas.height === Math.max(1, Math.round(this.element.clientHeight * ratio));
  }
}

export class SliceViews {
  // The user moved the crosshair (a click, a drag, the wheel).
  onChange = () => {};
  private readonly views: SliceView[];
  private dataset: DatasetInfo | null = null;
  private point: Voxel = [0, 0, 0];
  private pending: Voxel | null = null; // a crosshair set before its dataset came
  private visible = false;
  private dragging: SliceView | null = null;

  constructor(container: HTMLElement, private readonly viewer: Viewer, private readonly sources: SliceSources) {
    this.views = ([2, 1, 0] as Axis[]).map((a) => new SliceView(a, sources.toast));
    container.append(...this.views.map((v) => v.element));
  }

  // The crosshair, in voxels (i, j, k): the planes the three views show.
  get crosshair(): Voxel {
    return [...this.point];
  }

  set crosshair(v: Voxel) {
    if (!this.dataset) {
      this.pending = [...v];
      return;
    }
    const dims = this.dataset.dims;
    this.point = [0, 1, 2].map((a) => clampIndex(Number(v[a]) || 0, dims[a])) as Voxel;
    this.moved();
  }

  // Whether the slice views are on screen (layout.ts): hidden, they ask the gateway for nothing.
  get shown(): boolean {
    return this.visible;
  }

  set shown(on: boolean) {
    this.visible = on;
    this.moved();
  }

  // What the views show changed (the transfer function's colours or window, the planes switch):
  // they draw again, and ask for what they now need.
  refresh(): void {
    this.moved();
  }

  wire(): void {
    for (const view of this.views) {
      const c = view.canvas;
      c.addEventListener("pointerdown", (e) => {
        this.dragging = view;
        c.setPointerCapture(e.pointerId);
        this.pointAt(view, e);
      });
      c.addEventListener("pointermove", (e) => this.dragging === view && this.pointAt(view, e));
      c.addEventListener("pointerup", () => (this.dragging = null));
      c.addEventListener("pointercancel", () => (this.dragging = null));
      c.addEventListener("wheel", (e) => {
        e.preventDefault();
        if (!this.dataset || !e.deltaY) return;
        const next = [...this.point] as Voxel;
        next[view.axis] = paged(next[view.axis], Math.sign(e.deltaY), this.dataset.dims[view.axis]);
        this.userMoved(next);
      }, { passive: false });
    }
  }

  // Each animation frame: a new dataset (the session's) starts at its middle, or where the
  // crosshair was set before it came; views whose size changed draw again.
  start(): void {
    const tick = () => {
      const d = this.sources.dataset();
      if (d !== this.dataset) {
        this.dataset = d;
        for (const v of this.views) v.clear();
        if (d) this.crosshair = this.pending ?? (d.dims.map((n) => Math.floor(n / 2)) as Voxel);
        this.pending = null;
      }
      if (this.visible && d) {
        for (const v of this.views) if (v.dirty || !v.sized()) v.draw(d, this.point);
      }
      requestAnimationFrame(tick);
    };
    requestAnimationFrame(tick);
  }

  private pointAt(view: SliceView, e: PointerEvent): void {
    const d = this.dataset;
    if (!d) return;
    const box = view.canvas.getBoundingClientRect();
    const [u, v] = inPlane(view.axis);
    const [cu, cv] = toVoxel(view.rect, d.dims[u], d.dims[v], e.clientX - box.left, e.clientY - box.top);
    const next = [...this.point] as Voxel;
    next[u] = cu;
    next[v] = cv;
    this.userMoved(next);
  }

  private userMoved(next: Voxel): void {
    if (next.every((x, a) => x === this.point[a])) return;
    this.point = next;
    this.moved();
    this.onChange();
  }

  // The crosshair, the look or the visibility changed: every view redraws and asks for its plane;
  // the 3D view's marks follow.
  private moved(): void {
    const d = this.dataset;
    for (const v of this.views) v.dirty = true;
    const on = this.visible && d !== null;
    if (on) {
      const look = this.sources.look();
      for (const v of this.views) {
        const q = new URLSearchParams({ axis: "xyz"[v.axis], index: String(this.point[v.axis]),
          tf: look.preset, window: look.window.join(",") });
        v.want(`/api/v1/datasets/${encodeURIComponent(d.id)}/slice?${q}`);
      }
    }
    replaceMarks(this.viewer.marks, on ? crosshairMarks(worldAt(this.point, d.spacing), volumeBox(d.dims, d.spacing), this.sources.planes()) : []);
    this.viewer.dirty = true;
  }
}

// The heads-up display (frame rate, latency, the last frame's figures and a bar per worker), the
// worker tint over the view, the connection indicator and toasts. The HUD's text comes from pure functions, unit-tested.
import type { State } from "./connection";
import { element } from "./dom";
import type { Frame } from "./gen/rendasunder/v1/session_pb";

const WORKER_COLOURS = ["#e6194b", "#3cb44b", "#4363d8", "#f58231", "#911eb4", "#42d4f4", "#f032e6", "#bfef45"];
export const workerColour = (worker: number): string => WORKER_COLOURS[worker % WORKER_COLOURS.length];

// The last frame's figures, as the probe shows them.
export interface FrameFigures {
  level: number;
  scale: number;
  width: number;
  height: number;
  refined: boolean;
  bytes: number;
}

export interface FrameLines {
  lines: string[];
  workers: { text: string; percent: number; colour: string }[]; // bar lengths: of the slowest worker
}

export function frameLines(f: Frame, decodeMs: number): FrameLines {
  const workers = f.stats?.workers ?? [];
  const max = Math.max(1e-9, ...workers.map((w) => w.projectMs));
  return {
    lines: [
      `${f.width}×${f.height} · level ${f.resolutionLevel}${f.refined ? " · refined" : ""}`,
      `${(f.image.length / 1024).toFixed(1)} kB · render ${f.renderMs.toFixed(0)} ms · decode ${decodeMs.toFixed(1)} ms`,
      `balance ${(f.stats?.measuredBalance ?? 1).toFixed(2)}`,
    ],
    workers: workers.map((w) => ({
      text: `worker ${w.worker}: ${w.projectMs.toFixed(1)} ms`,
      percent: (100 * w.projectMs) / max,
      colour: workerColour(w.worker),
    })),
  };
}

const COMPACT_LINES = 2; // the rate, and the frame's size and level

export const rateLine = (framesLastSecond: number, latencyMs: number): string =>
  `${framesLastSecond} fps · latency ${latencyMs.toFixed(0)} ms`;

// Appended to the rate line while the session is shared live (panel-share.ts).
export const watchingText = (watchers: number): string => (watchers > 0 ? ` · ${watchers} watching` : "");

export class Hud {
  frames = 0;
  last: FrameFigures | null = null;
  watchers = 0; // watching this session live
  private times: number[] = []; // of the frames in the last second
  private latency = 0; // camera sent to frame decoded, of the last frame that answered one
  private lines: FrameLines = { lines: [], workers: [] };
  private shownRate = ""; // the rate line on screen; with no new frame, unchanged text is not redrawn
  private fresh = false;

  constructor(private readonly el: HTMLElement) {}

  frame(f: Frame, decodeMs: number, now: number): void {
    this.frames++;
    this.times.push(now);
    if (f.cameraSequence) this.latency = now - f.clientTimeMs;
    this.last = { level: f.resolutionLevel, scale: f.scale, width: f.width, height: f.height, refined: f.refined, bytes: f.image.length };
    this.lines = frameLines(f, decodeMs);
    this.fresh = true;
  }

  draw(now: number): void {
    this.times = this.times.filter((t) => now - t < 1000);
    const rate = rateLine(this.times.length, this.latency) + watchingText(this.watchers);
    if (rate === this.shownRate && !this.fresh) return;
    this.shownRate = rate;
    this.fresh = false;
    // Past the first two lines is detail, which a compact HUD (a phone, a short window) leaves out.
    const workers = this.lines.workers.flatMap((w) => {
      const bar = element("div", "", "bar detail");
      bar.style.width = `${w.percent}%`;
      bar.style.background = w.colour;
      return [element("div", w.text, "detail"), bar];
    });
    const lines = [rate, ...this.lines.lines].map((t, i) => element("div", t, i < COMPACT_LINES ? "" : "detail"));
    this.el.replaceChildren(...lines, ...workers);
  }
}

// The thesis' cover picture: each brick's screen footprint tinted by the worker that rendered it,
// drawn back to front so nearer bricks' tints lie on top.
export class Tint {
  constructor(private readonly layer: HTMLCanvasElement, private readonly on: () => boolean) {}

  draw(f: Frame): void {
    const layer = this.layer, g = layer.getContext("2d");
    if (!g) return;
    layer.width = layer.clientWidth;
    layer.height = layer.clientHeight;
    g.clearRect(0, 0, layer.width, layer.height);
    if (!this.on() || !f.stats) return;
    const sx = layer.width / f.width, sy = layer.height / f.height;
    g.globalAlpha = 0.18;
    for (const b of [...f.stats.footprints].reverse()) {
      const r = b.rect;
      if (!r) continue;
      g.fillStyle = workerColour(b.worker);
      g.fillRect(r.x0 * sx, r.y0 * sy, (r.x1 - r.x0) * sx, (r.y1 - r.y0) * sy);
    }
  }
}

// The connection indicator.
export function showState(el: HTMLElement, s: State): void {
  el.dataset.state = s;
  el.textContent = s === "connected" ? "connected" : s === "reconnecting" ? "reconnecting…" : s === "closed" ? "closed" : "connecting…";
}

// Messages, errors mostly, shown for six seconds at the top of the view, the newest first; a burst
// keeps only the newest few, so toasts never pile down over the picture.
export const MAX_TOASTS = 3;

export function toaster(container: HTMLElement): (message: string) => void {
  return (message) => {
    const el = element("div", message);
    el.title = message; // a long one is cut to two lines
    container.prepend(el);
    while (container.children.length > MAX_TOASTS) container.lastElementChild?.remove();
    setTimeout(() => el.remove(), 6000);
  };
}

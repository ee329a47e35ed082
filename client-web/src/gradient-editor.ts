// The gradient-opacity curve: a factor over the gradient's magnitude that multiplies each
// sample's opacity (VTK's and Slicer's gradient opacity), edited as the opacity curve is
// (tfeditor.ts's CurveEditor) over the histogram of the dataset's gradient magnitude
// (GET /api/v1/datasets/{id}/gradient-histogram). Magnitudes are the renderer's: value per unit
// of world length. Off, the transfer function has no "gradient_opacity" at all, and the renderer
// takes no gradient for it.
import { create } from "@bufbuild/protobuf";
import { token } from "./api";
import { TransferFunction_GradientPointSchema, type TransferFunction } from "./gen/rendasunder/v1/render_pb";
import { CurveEditor, type Point } from "./tfeditor";

// GET /api/v1/datasets/{id}/gradient-histogram: counts over equal bins of [0, range[1]].
export interface GradientHistogram {
  bins: number;
  range: [number, number];
  counts: number[];
  samples: number;
}

// (Here rather than in api.ts, whose request helper is its own: the same bearer token, and the
// gateway's error message when there is one.)
export async function fetchGradientHistogram(dataset: string): Promise<GradientHistogram> {
  const r = await fetch(`/api/v1/datasets/${encodeURIComponent(dataset)}/gradient-histogram`,
    { headers: token ? { Authorization: `Bearer ${token}` } : {} });
  const body = await r.json().catch(() => null);
  if (!r.ok) throw new Error(body?.error?.message ?? `${r.status} ${r.statusText}`);
  return body as GradientHistogram;
}

export interface GradientState {
  on: boolean;
  points: Point[]; // [magnitude, factor], by increasing magnitude
}

// The first curve over magnitudes up to `top`: flat regions (low gradient) vanish, surfaces
// (gradient above a fifth of the range) keep their opacity.
export const defaultGradient = (top: number): Point[] => [[0, 0], [top * 0.2, 1], [top, 1]];

// The transfer function's JSON (codec.ts's TfJson) with a gradient-opacity curve, or without.
export interface GradientJson {
  gradient_opacity?: Point[];
}

// What the curve adds to the transfer function's JSON: nothing when off.
export function gradientJson(s: GradientState): GradientJson {
  if (!s.on || !s.points.length) return {};
  return { gradient_opacity: s.points.map(([m, f]) => [Math.max(0, m), Math.max(0, Math.min(1, f))] as Point) };
}

// The transfer function's message with the JSON's gradient-opacity curve, if it has one.
export function withGradient(p: TransferFunction, tf: GradientJson): TransferFunction {
  p.gradientOpacity = (tf.gradient_opacity ?? []).map(([magnitude, factor]) =>
    create(TransferFunction_GradientPointSchema, { magnitude, factor }));
  return p;
}

export class GradientEditor extends CurveEditor {
  state: GradientState = { on: false, points: [] };
  private linked = false; // the curve is a link's: the histogram that follows it keeps it

  protected get points(): Point[] {
    return this.state.points;
  }

  protected set points(p: Point[]) {
    this.state.points = p;
  }

  // A dataset's histogram: the axis spans its range, and the curve starts over (but for a link's,
  // set for this dataset before its histogram came).
  setHistogram(h: GradientHistogram): void {
    this.histogram = Array.isArray(h.counts) ? h.counts.filter(Number.isFinite) : [];
    const top = h.range?.[1];
    this.xMax = Number.isFinite(top) && top > 0 ? top : 1;
    if (!this.linked) this.state.points = defaultGradient(this.xMax);
    this.linked = false;
    this.draw();
  }

  // A link's curve, on (checked points: urlstate.ts), for the dataset whose histogram is coming.
  setLinked(points: Point[]): void {
    this.state = { on: true, points: points.map(([m, f]) => [m, f] as Point) };
    this.linked = true;
    this.draw();
  }
}

// A view as a link carries it (Neuroglancer's URL state): the dataset, the camera, the transfer
// function (a preset placed by window and level, the opacity curve and the gradient-opacity curve),
// shading, the render mode, the clip plane, the clip box and the layout. In the page's fragment it
// reads
//   #dataset=ct&camera=EX,EY,EZ,CX,CY,CZ,UX,UY,UZ,FOV&tf=PRESET,WINDOW,LEVEL&opacity=V,A;V,A&
//    gradient_opacity=M,F;M,F&clip_box=X0,Y0,Z0,X1,Y1,Z1&...
// and a long one is kept by the gateway (POST /api/v1/views) as #view=ID; a watch link is
// #watch=TOKEN. The JSON form is the gateway's (server/gateway/views.py). Whatever a link says is
// hostile input: `checkView` takes only known keys and finite numbers in range, or says what is
// wrong. Pure functions, unit-tested. A label map's colours, once edited, go as
// labels=ID,RRGGBB,A;... (panel-labels.ts reads and checks them).
import { Cam, length, V3, valid } from "./camera";
import { checkLabels, encodeLabels, type LabelMap, parseLabels } from "./panel-labels";

export interface ViewTf {
  preset: string;
  window: number; // (0, 1]
  level: number; // [0, 1]
  opacity: [number, number][]; // [value, alpha], by increasing value
  gradient_opacity?: [number, number][]; // [magnitude >= 0, factor], by increasing magnitude; absent: off
}

export type Mode = "composite" | "mip";

export interface ViewState {
  v: 1;
  dataset: string;
  camera: Cam;
  tf?: ViewTf;
  shading: boolean;
  mode: Mode;
  clip?: { normal: V3; depth: number }; // depth from the centre, in half diagonals, [-1, 1]
  clip_box?: { min: V3; max: V3 }; // what is kept, in world units, min <= max
  layout?: string;
  labels?: LabelMap; // a label map's, by id, as edited; absent: the labels preset's
}

// What the fragment holds instead of a view.
export type Fragment = { view: ViewState } | { stored: string } | { watch: string } | { error: string } | null;

export const MAX_POINTS = 4096; // the core's, per curve
export const INLINE_LIMIT = 1500; // longer fragments are kept by the gateway for a short link
const ID = /^[A-Za-z0-9_][A-Za-z0-9_.-]{0,127}$/;
const LAYOUT = /^[A-Za-z0-9_.+-]{1,32}$/;
const TOKEN = /^[A-Za-z0-9_-]{16,128}$/;
const VIEW_ID = /^[A-Za-z0-9_-]{16}$/;

const num = (x: number, digits = 9): string => String(Number(x.toPrecision(digits)));

export function encodeFragment(s: ViewState): string {
  const c = s.camera;
  const parts = [
    `dataset=${encodeURIComponent(s.dataset)}`,
    `camera=${[...c.eye, ...c.center, ...c.up, c.fov].map((x) => num(x)).join(",")}`,
  ];
  if (s.tf) {
    parts.push(`tf=${encodeURIComponent(s.tf.preset)},${num(s.tf.window, 6)},${num(s.tf.level, 6)}`);
    parts.push(`opacity=${s.tf.opacity.map(([v, a]) => `${num(v, 7)},${num(a, 6)}`).join(";")}`);
    if (s.tf.gradient_opacity) parts.push(`gradient_opacity=${s.tf.gradient_opacity.map(([m, f]) => `${num(m, 7)},${num(f, 6)}`).join(";")}`);
  }
  if (s.shading) parts.push("shading=1");
  if (s.mode !== "composite") parts.push(`mode=${s.mode}`);
  if (s.clip) parts.push(`clip=${[...s.clip.normal, s.clip.depth].map((x) => num(x)).join(",")}`);
  if (s.clip_box) parts.push(`clip_box=${[...s.clip_box.min, ...s.clip_box.max].map((x) => num(x)).join(",")}`);
  if (s.layout) parts.push(`layout=${encodeURIComponent(s.layout)}`);
  if (s.labels) parts.push(`labels=${encodeLabels(s.labels)}`);
  return parts.join("&");
}

const numbers = (text: string): number[] => (text === "" ? [] : text.split(",").map((t) => (/^[-+0-9.eE]+$/.test(t) ? Number(t) : NaN)));

const KEYS = ["dataset", "camera", "tf", "opacity", "gradient_opacity", "shading", "mode", "clip", "clip_box", "layout", "labels"];
const TF_CURVES = ["opacity", "gradient_opacity"]; // keys of the fragment that are parts of tf in a view

// The fragment (location.hash, with or without its '#'), read but not yet checked.
export function parseFragment(hash: string): Fragment {
  const text = hash.replace(/^#/, "");
  if (!text) return null;
  const fields = new Map<string, string>();
  for (const part of text.split("&")) {
    const eq = part.indexOf("=");
    const key = eq < 0 ? part : part.slice(0, eq);
    let value: string;
    try {
      value = decodeURIComponent(eq < 0 ? "" : part.slice(eq + 1));
    } catch {
      return { error: `the link's "${key.slice(0, 32)}" is not valid text` };
    }
    if (fields.has(key)) return { error: `the link says "${key.slice(0, 32)}" twice` };
    fields.set(key, value);
  }
  if (fields.has("watch")) {
    const token = fields.get("watch") ?? "";
    return fields.size === 1 && TOKEN.test(token) ? { watch: token } : { error: "the watch link is not valid" };
  }
  if (fields.has("view")) {
    const id = fields.get("view") ?? "";
    return fields.size === 1 && VIEW_ID.test(id) ? { stored: id } : { error: "the view id in the link is not valid" };
  }
  const unknown = [...fields.keys()].find((k) => !KEYS.includes(k));
  if (unknown !== undefined) return { error: `the link has an unknown key "${unknown.slice(0, 32)}"` };
  const cam = numbers(fields.get("camera") ?? "");
  const view: Record<string, unknown> = {
    v: 1,
    dataset: fields.get("dataset"),
    camera: cam.length === 10 ? { eye: cam.slice(0, 3), center: cam.slice(3, 6), up: cam.slice(6, 9), fov: cam[9] } : cam,
    shading: fields.has("shading") ? ({ 1: true, 0: false } as Record<string, boolean>)[fields.get("shading") ?? ""] ?? "?" : false,
    mode: fields.get("mode") ?? "composite",
  };
  if (fields.has("tf") || TF_CURVES.some((k) => fields.has(k))) {
    const [preset, ...wl] = (fields.get("tf") ?? "").split(",");
    const [window, level] = numbers(wl.join(","));
    const curve = (key: string) => (fields.get(key) ?? "").split(";").map((p) => numbers(p));
    const tf: Record<string, unknown> = { preset, window, level, opacity: curve("opacity") };
    if (fields.has("gradient_opacity")) tf.gradient_opacity = curve("gradient_opacity");
    view.tf = tf;
  }
  if (fields.has("clip")) {
    const c = numbers(fields.get("clip") ?? "");
    view.clip = c.length === 4 ? { normal: c.slice(0, 3), depth: c[3] } : c;
  }
  if (fields.has("clip_box")) {
    const b = numbers(fields.get("clip_box") ?? "");
    view.clip_box = b.length === 6 ? { min: b.slice(0, 3), max: b.slice(3) } : b;
  }
  if (fields.has("layout")) view.layout = fields.get("layout");
  if (fields.has("labels")) {
    const labels = parseLabels(fields.get("labels") ?? "");
    if (typeof labels === "string") return { error: labels };
    view.labels = labels;
  }
  const checked = checkView(view);
  return typeof checked === "string" ? { error: checked } : { view: checked };
}

const isObject = (x: unknown): x is Record<string, unknown> => typeof x === "object" && x !== null && !Array.isArray(x);
const finite = (x: unknown): x is number => typeof x === "number" && Number.isFinite(x) && Math.abs(x) <= 3.4e38;
const vec3 = (x: unknown): x is V3 => Array.isArray(x) && x.length === 3 && x.every(finite);

function only(o: Record<string, unknown>, keys: string[], where: string): string | null {
  const extra = Object.keys(o).find((k) => !keys.includes(k));
  return extra === undefined ? null : `${where} has an unknown key "${extra.slice(0, 32)}"`;
}

// A curve of 1 to MAX_POINTS points [x >= xMin, y in [0, 1]] by increasing x, or what is wrong
// (`point`: what a point must be).
function checkCurve(c: unknown, name: string, x: string, point: string, xMin = -Infinity): [number, number][] | string {
  if (!Array.isArray(c) || c.length < 1 || c.length > MAX_POINTS) return `the ${name} curve needs 1 to ${MAX_POINTS} points`;
  for (const p of c) {
    if (!Array.isArray(p) || p.length !== 2 || !p.every(finite) || p[0] < xMin || p[1] < 0 || p[1] > 1) return point;
  }
  if (c.some((p, i) => i > 0 && p[0] < c[i - 1][0])) return `the ${name} curve's ${x}s decrease`;
  return c.map(([a, b]) => [a, b] as [number, number]);
}

function checkTf(t: unknown): ViewTf | string {
  if (!isObject(t)) return "tf is not an object";
  const bad = only(t, ["preset", "window", "level", ...TF_CURVES], "tf");
  if (bad) return bad;
  const { preset, window, level } = t;
  if (typeof preset !== "string" || !ID.test(preset)) return "tf's preset is not a preset name";
  if (!finite(window) || window <= 0 || window > 1) return "tf's window is not a number in (0, 1]";
  if (!finite(level) || level < 0 || level > 1) return "tf's level is not a number in [0, 1]";
  const opacity = checkCurve(t.opacity, "opacity", "value", "an opacity point is not [value, alpha in 0..1]");
  if (typeof opacity === "string") return opacity;
  const tf: ViewTf = { preset, window, level, opacity };
  if (t.gradient_opacity !== undefined) {
    const g = checkCurve(t.gradient_opacity, "gradient-opacity", "magnitude", "a gradient-opacity point is not [magnitude >= 0, factor in 0..1]", 0);
    if (typeof g === "string") return g;
    tf.gradient_opacity = g;
  }
  return tf;
}

// A view from a link or from the gateway, or what is wrong with it.
export function checkView(x: unknown): ViewState | string {
  if (!isObject(x)) return "the view is not an object";
  const bad = only(x, ["v", ...KEYS.filter((k) => !TF_CURVES.includes(k))], "the view");
  if (bad) return bad;
  if (x.v !== 1) return "the view is of an unknown version";
  if (typeof x.dataset !== "string" || !ID.test(x.dataset)) return "the view's dataset is not a dataset id";
  const c = x.camera;
  if (!isObject(c) || only(c, ["eye", "center", "up", "fov"], "camera") || !vec3(c.eye) || !vec3(c.center) || !vec3(c.up) || !finite(c.fov)) {
    return "the view's camera is not eye, center, up (3 numbers each) and fov";
  }
  const camera: Cam = { eye: c.eye, center: c.center, up: c.up, fov: c.fov };
  if (!valid(camera)) return "the view's camera is degenerate (eye at the centre, up along the view, or fov outside 0..180)";
  if (typeof x.shading !== "boolean") return "shading is not true or false";
  if (x.mode !== "composite" && x.mode !== "mip") return "the mode is not composite or mip";
  const view: ViewState = { v: 1, dataset: x.dataset, camera, shading: x.shading, mode: x.mode };
  if (x.tf !== undefined) {
    const tf = checkTf(x.tf);
    if (typeof tf === "string") return tf;
    view.tf = tf;
  }
  if (x.clip !== undefined) {
    const k = x.clip;
    if (!isObject(k) || only(k, ["normal", "depth"], "clip") || !vec3(k.normal) || length(k.normal) === 0 || !finite(k.depth) || Math.abs(k.depth) > 1) {
      return "the clip plane is not a non-zero normal and a depth in [-1, 1]";
    }
    view.clip = { normal: k.normal, depth: k.depth };
  }
  if (x.clip_box !== undefined) {
    const b = x.clip_box;
    if (!isObject(b) || only(b, ["min", "max"], "clip_box") || !vec3(b.min) || !vec3(b.max) || b.min.some((lo, a) => lo > (b.max as V3)[a])) {
      return "the clip box is not min and max (3 finite numbers each) with min <= max";
    }
    view.clip_box = { min: [...b.min], max: [...b.max] };
  }
  if (x.layout !== undefined) {
    if (typeof x.layout !== "string" || !LAYOUT.test(x.layout)) return "the layout is not a layout name";
    view.layout = x.layout;
  }
  if (x.labels !== undefined) {
    const labels = checkLabels(x.labels);
    if (typeof labels === "string") return labels;
    view.labels = labels;
  }
  return view;
}

// A trailing throttle: `run` at most once every `ms`, last call wins.
export function throttle(run: () => void, ms: number): () => void {
  let timer: ReturnType<typeof setTimeout> | null = null;
  return () => {
    if (timer !== null) return;
    timer = setTimeout(() => {
      timer = null;
      run();
    }, ms);
  };
}

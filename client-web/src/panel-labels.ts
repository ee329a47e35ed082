// The Labels panel (issue 19, item 4): a label map (a dataset of kind "labels") gets a list of its
// label ids, each with a colour swatch, a show/hide toggle and an opacity slider, and show all /
// hide all, instead of the scalar curve and colour map. Its transfer function is the categorical
// one of the label-map contract, {"labels": {"ID": [r, g, b, a], ...}}: colours start as the
// labels preset's, and a hidden label goes with a = 0 (so the map is never empty: an empty one
// would be no transfer function at all on the wire). What the gateway and the link say is
// hostile: ids are integers 0..65535, at most MAX_LABELS of them, colours numbers in [0, 1].
import { create } from "@bufbuild/protobuf";
import { byId, element } from "./dom";
import { TransferFunction_LabelColorSchema, type TransferFunction } from "./gen/rendasunder/v1/render_pb";

export type Rgb = [number, number, number];
export type Rgba = [number, number, number, number];
export type LabelMap = Record<string, Rgba>; // decimal id -> [r, g, b, a]

export interface Label {
  id: number;
  color: Rgb;
  opacity: number; // the slider's, kept while hidden
  shown: boolean;
}

// The transfer function's JSON of a label map: no scalar curve or colour map.
export interface LabelsJson {
  labels?: LabelMap;
}

export const MAX_LABELS = 4096; // the core's (CoreDefaults.transfer_function_points)
export const MAX_ID = 65535;

const isId = (x: unknown): x is number => Number.isInteger(x) && (x as number) >= 0 && (x as number) <= MAX_ID;
const unit = (x: unknown): x is number => typeof x === "number" && Number.isFinite(x) && x >= 0 && x <= 1;
const clamp01 = (x: number): number => Math.max(0, Math.min(1, Number.isFinite(x) ? x : 0));
// A canonical decimal id: what JSON keys and links spell ("7", never "07" or "7.0").
export const ID_TEXT = /^(0|[1-9][0-9]{0,4})$/;

// A dataset's label ids if it is a label map, else null: kind "labels", or a "labels" list without
// a kind (the shared frog's meta.json). Ids that are not integers 0..65535 are left out; the rest
// are kept once, in order, at most MAX_LABELS.
export function labelIds(d: unknown): number[] | null {
  const { kind, labels } = (d ?? {}) as { kind?: unknown; labels?: unknown };
  if (kind !== "labels" && !(kind === undefined && Array.isArray(labels))) return null;
  const ids = Array.isArray(labels) ? labels.filter(isId) : [];
  return [...new Set(ids)].sort((a, b) => a - b).slice(0, MAX_LABELS);
}

// A preset's label colours if it is a label map's preset (it has a "labels" object), else null.
// Entries that are not an id and four numbers in [0, 1] are left out.
export function presetLabels(p: unknown): Map<number, Rgba> | null {
  const labels = (p as { labels?: unknown } | null)?.labels;
  if (typeof labels !== "object" || labels === null || Array.isArray(labels)) return null;
  const out = new Map<number, Rgba>();
  for (const [key, c] of Object.entries(labels)) {
    if (ID_TEXT.test(key) && Number(key) <= MAX_ID && Array.isArray(c) && c.length === 4 && c.every(unit)) {
      out.set(Number(key), [c[0], c[1], c[2], c[3]]);
    }
  }
  return out;
}

// A colour for an id the preset has none for (the background, or ids past the preset's): hues a
// golden angle apart, so neighbouring ids differ.
export function paletteColor(id: number): Rgb {
  const h = ((id * 137.508) % 360) / 60, s = 0.6, l = 0.55;
  const c = (1 - Math.abs(2 * l - 1)) * s, x = c * (1 - Math.abs((h % 2) - 1)), m = l - c / 2;
  const [r, g, b] = [[c, x, 0], [x, c, 0], [0, c, x], [0, x, c], [x, 0, c], [c, 0, x]][Math.floor(h) % 6];
  return [r + m, g + m, b + m];
}

// The first view of a label map: the preset's colour and opacity for each id it has; an id it
// has none for starts hidden. With no ids listed by the dataset, the preset's ids.
export function initialLabels(ids: number[], preset: Map<number, Rgba> | null): Label[] {
  const list = ids.length ? ids : [...(preset?.keys() ?? [])].sort((a, b) => a - b).slice(0, MAX_LABELS);
  return list.map((id) => {
    const c = preset?.get(id);
    return c ? { id, color: [c[0], c[1], c[2]], opacity: c[3], shown: true } : { id, color: paletteColor(id), opacity: 1, shown: false };
  });
}

// The map of the contract: every label, a hidden one with a = 0.
export function labelMap(labels: Label[]): LabelMap {
  return Object.fromEntries(labels.map((l) => [String(l.id), [...l.color.map(clamp01), l.shown ? clamp01(l.opacity) : 0] as Rgba]));
}

// The labels with a map's colours (a link's): an id the map gives a > 0 is shown at that opacity,
// one it gives a = 0 or leaves out is hidden (keeping its opacity for when it is shown again).
export function applyMap(labels: Label[], map: LabelMap): Label[] {
  return labels.map((l) => {
    const c = Object.hasOwn(map, String(l.id)) ? map[String(l.id)] : undefined;
    if (!c) return { ...l, shown: false };
    return { id: l.id, color: [c[0], c[1], c[2]], opacity: c[3] > 0 ? c[3] : l.opacity, shown: c[3] > 0 };
  });
}

// The transfer function's message with the JSON's labels, if it has them.
export function withLabels(p: TransferFunction, tf: LabelsJson): TransferFunction {
  p.labels = Object.entries(tf.labels ?? {}).map(([id, [r, g, b, a]]) =>
    create(TransferFunction_LabelColorSchema, { id: Number(id), r, g, b, a }));
  return p;
}

// A label map in a link (urlstate.ts): ID,RRGGBB,A;ID,RRGGBB,A... (a channel to the swatch's 8 bits,
// the opacity to 4 digits); "" is a map of none.
export function encodeLabels(map: LabelMap): string {
  return Object.entries(map).map(([id, [r, g, b, a]]) => `${id},${toHex([r, g, b]).slice(1)},${Number(a.toPrecision(4))}`).join(";");
}

// A link's labels back to a map, to be checked (checkLabels), or what is wrong with the text.
export function parseLabels(text: string): Record<string, number[]> | string {
  const out: Record<string, number[]> = {};
  for (const entry of text === "" ? [] : text.split(";")) {
    const [id, hex, a, ...rest] = entry.split(",");
    const rgb = /^[0-9a-f]{6}$/i.test(hex ?? "") ? fromHex(hex) : null;
    if (!ID_TEXT.test(id) || !rgb || a === undefined || !/^[0-9.eE+-]+$/.test(a) || rest.length) {
      return "the link's labels are not ID,RRGGBB,OPACITY;...";
    }
    if (Object.hasOwn(out, id)) return `the link says label ${id} twice`;
    out[id] = [...rgb, Number(a)];
  }
  return out;
}

// A label map from a link or from the gateway, or what is wrong with it.
export function checkLabels(x: unknown): LabelMap | string {
  if (typeof x !== "object" || x === null || Array.isArray(x)) return "the labels are not an object of id: [r, g, b, a]";
  const entries = Object.entries(x);
  if (entries.length > MAX_LABELS) return `the labels are more than ${MAX_LABELS}`;
  for (const [id, c] of entries) {
    if (!ID_TEXT.test(id) || Number(id) > MAX_ID) return `the label id "${id.slice(0, 32)}" is not a number 0..${MAX_ID}`;
    if (!Array.isArray(c) || c.length !== 4 || !c.every(unit)) return `label ${id} is not [r, g, b, a] in 0..1`;
  }
  return Object.fromEntries(entries.map(([id, c]) => [id, [...c] as Rgba]));
}

export const toHex = (c: Rgb): string => `#${c.map((x) => Math.round(clamp01(x) * 255).toString(16).padStart(2, "0")).join("")}`;

export function fromHex(text: string): Rgb | null {
  const m = /^#?([0-9a-f]{2})([0-9a-f]{2})([0-9a-f]{2})$/i.exec(text);
  return m ? [1, 2, 3].map((i) => parseInt(m[i], 16) / 255) as Rgb : null;
}

// The panel: #label-list's rows, #labels-show-all and #labels-hide-all.
export class LabelsPanel {
  onChange = () => {};
  edited = false; // by the user (or a link) since the dataset's first view: the page's link carries the map
  labels: Label[] = [];
  private ids: number[] = [];
  private readonly list = byId<HTMLUListElement>("label-list");

  wire(): void {
    byId("labels-show-all").addEventListener("click", () => this.setAll(true));
    byId("labels-hide-all").addEventListener("click", () => this.setAll(false));
    // One listener for every row: the row's data-label names the label.
    this.list.addEventListener("input", (e) => this.edit(e.target as HTMLInputElement));
  }

  // A label map's ids and the preset's colours: the first view, not edited.
  setDataset(ids: number[], preset: Map<number, Rgba> | null): void {
    this.ids = ids;
    this.setPreset(preset);
    this.edited = false;
  }

  // Another labels preset: every label starts again from its colours.
  setPreset(preset: Map<number, Rgba> | null): void {
    this.labels = initialLabels(this.ids, preset);
    this.render();
  }

  json(): { opacity: []; color: []; labels: LabelMap } {
    return { opacity: [], color: [], labels: labelMap(this.labels) };
  }

  // What the page's link carries: the map once edited, else nothing (the preset's first view).
  link(): LabelMap | undefined {
    return this.edited ? labelMap(this.labels) : undefined;
  }

  // A link's map on screen.
  restore(map: LabelMap): void {
    this.labels = applyMap(this.labels, map);
    this.edited = true;
    this.render();
  }

  setAll(shown: boolean): void {
    this.labels = this.labels.map((l) => ({ ...l, shown }));
    this.changed();
    this.render();
  }

  private edit(input: HTMLInputElement): void {
    const row = input.closest<HTMLElement>("li[data-label]");
    const i = this.labels.findIndex((l) => String(l.id) === row?.dataset.label);
    if (i < 0) return;
    const l = { ...this.labels[i] };
    if (input.type === "checkbox") l.shown = input.checked;
    else if (input.type === "range") l.opacity = clamp01(Number(input.value) / 100);
    else if (input.type === "color") l.color = fromHex(input.value) ?? l.color;
    this.labels = this.labels.map((x, j) => (j === i ? l : x));
    row?.classList.toggle("hidden", !l.shown);
    this.changed();
  }

  private changed(): void {
    this.edited = true;
    this.onChange();
  }

  private render(): void {
    this.list.replaceChildren(...this.labels.map((l) => this.row(l)));
    byId("labels-count").textContent = `${this.labels.length} labels`;
  }

  private row(l: Label): HTMLLIElement {
    const li = element("li", "", l.shown ? "" : "hidden");
    li.dataset.label = String(l.id);
    const input = (type: string, what: string): HTMLInputElement => {
      const x = element("input");
      x.type = type;
      x.setAttribute("aria-label", `${what} of label ${l.id}`);
      return x;
    };
    const shown = input("checkbox", "shown");
    shown.checked = l.shown;
    const swatch = input("color", "colour");
    swatch.value = toHex(l.color);
    const opacity = input("range", "opacity");
    opacity.min = "0";
    opacity.max = "100";
    opacity.value = String(Math.round(clamp01(l.opacity) * 100));
    li.append(shown, swatch, element("span", String(l.id)), opacity);
    return li;
  }
}

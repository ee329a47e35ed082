// @vitest-environment happy-dom
/// <reference types="vite/client" />
// Label maps in the browser (issue 19, item 4): the labels panel's state becomes the contract's
// {"labels": {"ID": [r, g, b, a]}} (a hidden label at a = 0), on the wire as TransferFunction.labels;
// a dataset is a label map by its kind (or a bare "labels" list); hostile ids and preset entries are
// left out; the transfer-function panel shows the list for a label map and the curves for a scalar
// dataset, each with its own kind of presets.
import { fromBinary, toBinary } from "@bufbuild/protobuf";
import { afterEach, beforeEach, describe, expect, it, vi } from "vitest";
import type { DatasetInfo } from "../src/api";
import { tfToProto } from "../src/codec";
import { TransferFunctionSchema } from "../src/gen/rendasunder/v1/render_pb";
import {
  applyMap, fromHex, initialLabels, labelIds, labelMap, LabelsPanel, paletteColor, presetLabels, toHex, withLabels,
} from "../src/panel-labels";
import { TfPanel } from "../src/panel-tf";
import { TfEditor } from "../src/tfeditor";
import PAGE from "../index.html?raw"; // the page's own markup: the panel's elements as served

const PRESET = presetLabels({ labels: { "1": [1, 0, 0, 1], "2": [0, 1, 0, 0.5], "3": [0, 0, 1, 1] } })!;

function page(): void {
  document.body.innerHTML = /<body>([\s\S]*)<\/body>/.exec(PAGE)![1].replace(/<script[\s\S]*?<\/script>/g, "");
}

describe("which datasets are label maps", () => {
  it("takes kind labels, or a labels list without a kind", () => {
    expect(labelIds({ kind: "labels", labels: [3, 1, 2] })).toEqual([1, 2, 3]);
    expect(labelIds({ labels: [0, 29, 7] })).toEqual([0, 7, 29]); // the shared frog's meta
    expect(labelIds({ kind: "labels" })).toEqual([]);
    expect(labelIds({ kind: "scalar", labels: [1] })).toBeNull();
    expect(labelIds({ id: "ct" })).toBeNull();
    expect(labelIds(null)).toBeNull();
  });

  it("keeps only ids 0..65535, once, at most 4096", () => {
    expect(labelIds({ kind: "labels", labels: [1, 1, -1, 65536, 2.5, "3", NaN, null, 65535, 0] })).toEqual([0, 1, 65535]);
    expect(labelIds({ kind: "labels", labels: "1,2" })).toEqual([]);
    expect(labelIds({ kind: "labels", labels: Array.from({ length: 5000 }, (_, i) => i) })).toHaveLength(4096);
  });
});

describe("a labels preset", () => {
  it("is one with a labels object; its bad entries are left out", () => {
    expect(presetLabels({ opacity: [[0, 0]], color: [[0, 0, 0, 0]] })).toBeNull();
    expect(presetLabels({ labels: [[1, 0, 0, 0, 1]] })).toBeNull();
    const p = presetLabels({ labels: { "1": [1, 0, 0, 1], "07": [1, 1, 1, 1], "2": [2, 0, 0, 1], "3": [0, 0, 1], "4": [0, 0, NaN, 1], "70000": [1, 1, 1, 1], "5": [0.5, 0.5, 0.5, 0] } });
    expect([...p!.entries()]).toEqual([[1, [1, 0, 0, 1]], [5, [0.5, 0.5, 0.5, 0]]]);
  });
});

describe("the labels' state as a transfer function", () => {
  it("starts from the preset's colours; an id it has no colour for starts hidden", () => {
    const labels = initialLabels([0, 1, 2, 3], PRESET);
    expect(labels[0]).toEqual({ id: 0, color: paletteColor(0), opacity: 1, shown: false });
    expect(labels.slice(1)).toEqual([
      { id: 1, color: [1, 0, 0], opacity: 1, shown: true },
      { id: 2, color: [0, 1, 0], opacity: 0.5, shown: true },
      { id: 3, color: [0, 0, 1], opacity: 1, shown: true },
    ]);
    expect(labelMap(labels)).toEqual({ "0": [...paletteColor(0), 0], "1": [1, 0, 0, 1], "2": [0, 1, 0, 0.5], "3": [0, 0, 1, 1] });
    expect(initialLabels([], PRESET).map((l) => l.id)).toEqual([1, 2, 3]); // no ids listed: the preset's
  });

  it("sends a hidden label with a = 0, and clamps what it sends to [0, 1]", () => {
    const labels = initialLabels([1, 2], PRESET);
    labels[0].shown = false;
    labels[1].opacity = 1.7;
    labels[1].color = [-0.5, 2, NaN];
    expect(labelMap(labels)).toEqual({ "1": [1, 0, 0, 0], "2": [0, 1, 0, 1] });
  });

  it("goes on the wire as TransferFunction.labels, with no curve or colour map", () => {
    const panel = (page(), new LabelsPanel());
    panel.setDataset([1, 2, 3], PRESET);
    panel.labels[1].shown = false;
    const tf = panel.json();
    const back = fromBinary(TransferFunctionSchema, toBinary(TransferFunctionSchema, withLabels(tfToProto(tf), tf)));
    expect(back.opacity).toEqual([]);
    expect(back.color).toEqual([]);
    expect(back.labels.map(({ id, r, g, b, a }) => [id, r, g, b, a])).toEqual([[1, 1, 0, 0, 1], [2, 0, 1, 0, 0], [3, 0, 0, 1, 1]]);
    expect(withLabels(tfToProto({ opacity: [[0, 0]], color: [] }), {}).labels).toEqual([]); // a scalar one has none
  });

  it("takes a link's map: a > 0 shown, a = 0 or left out hidden with its opacity kept", () => {
    const labels = initialLabels([1, 2, 3], PRESET);
    const back = applyMap(labels, { "1": [0.2, 0.4, 0.6, 0.25], "2": [1, 1, 1, 0], "9": [1, 1, 1, 1] });
    expect(back).toEqual([
      { id: 1, color: [0.2, 0.4, 0.6], opacity: 0.25, shown: true },
      { id: 2, color: [1, 1, 1], opacity: 0.5, shown: false },
      { id: 3, color: [0, 0, 1], opacity: 1, shown: false },
    ]);
    expect(applyMap(labels, JSON.parse('{"__proto__": [1, 1, 1, 1]}')).every((l) => !l.shown)).toBe(true);
  });

  it("spells colours as the swatch does", () => {
    expect(toHex([1, 0.5, 0])).toBe("#ff8000");
    expect(toHex([2, -1, NaN])).toBe("#ff0000");
    expect(fromHex("#ff8000")).toEqual([1, 128 / 255, 0]);
    expect(fromHex("red")).toBeNull();
    const c = paletteColor(7);
    expect(c.every((x) => x >= 0 && x <= 1)).toBe(true);
    expect(paletteColor(8)).not.toEqual(c);
  });
});

describe("the labels panel", () => {
  beforeEach(page);

  function panel(): { p: LabelsPanel; changes: () => number } {
    const p = new LabelsPanel();
    let n = 0;
    p.onChange = () => n++;
    p.wire();
    p.setDataset([0, 1, 2, 3], PRESET);
    return { p, changes: () => n };
  }

  const row = (id: number) => document.querySelector<HTMLElement>(`#label-list li[data-label="${id}"]`)!;
  const input = (id: number, type: string) => row(id).querySelector<HTMLInputElement>(`input[type=${type}]`)!;
  const edit = (el: HTMLInputElement, value: string | boolean) => {
    if (typeof value === "boolean") el.checked = value;
    else el.value = value;
    el.dispatchEvent(new Event("input", { bubbles: true }));
  };

  it("lists the ids with their swatch, toggle and opacity", () => {
    const { p } = panel();
    expect([...document.querySelectorAll<HTMLElement>("#label-list li")].map((li) => li.dataset.label)).toEqual(["0", "1", "2", "3"]);
    expect(input(1, "color").value).toBe("#ff0000");
    expect(input(2, "range").value).toBe("50");
    expect(input(0, "checkbox").checked).toBe(false);
    expect(input(1, "checkbox").checked).toBe(true);
    expect(document.querySelector("#labels-count")!.textContent).toBe("4 labels");
    expect(p.link()).toBeUndefined(); // the first view: the link says nothing of it
  });

  it("sends every edit: a hidden label, a colour, an opacity", () => {
    const { p, changes } = panel();
    edit(input(1, "checkbox"), false);
    expect(p.json().labels["1"]).toEqual([1, 0, 0, 0]);
    expect(row(1).classList.contains("hidden")).toBe(true);
    edit(input(3, "color"), "#336699");
    expect(p.json().labels["3"]).toEqual([0.2, 0.4, 0.6, 1]);
    edit(input(2, "range"), "20");
    expect(p.json().labels["2"]).toEqual([0, 1, 0, 0.2]);
    expect(changes()).toBe(3);
    edit(input(1, "checkbox"), true); // shown again at the opacity it had
    expect(p.json().labels["1"]).toEqual([1, 0, 0, 1]);
    expect(p.link()).toEqual(p.json().labels);
  });

  it("shows all and hides all", () => {
    const { p, changes } = panel();
    document.querySelector<HTMLButtonElement>("#labels-hide-all")!.click();
    expect(Object.values(p.json().labels).map((c) => c[3])).toEqual([0, 0, 0, 0]);
    expect([...document.querySelectorAll("#label-list li.hidden")]).toHaveLength(4);
    document.querySelector<HTMLButtonElement>("#labels-show-all")!.click();
    expect(Object.values(p.json().labels).map((c) => c[3])).toEqual([1, 1, 0.5, 1]);
    expect(input(0, "checkbox").checked).toBe(true);
    expect(changes()).toBe(2);
  });

  it("a new dataset starts from its preset again, not edited", () => {
    const { p } = panel();
    edit(input(1, "checkbox"), false);
    p.setDataset([2, 5], PRESET);
    expect(p.link()).toBeUndefined();
    expect(p.labels.map((l) => [l.id, l.shown])).toEqual([[2, true], [5, false]]);
  });
});

describe("the transfer-function panel by the dataset's kind", () => {
  const PRESETS = {
    bone: { opacity: [[0, 0], [255, 1]], color: [[0, 0, 0, 0], [255, 1, 1, 1]] },
    labels: { opacity: [], color: [], labels: { "1": [1, 0, 0, 1], "2": [0, 1, 0, 1] } },
  } as never;
  const dataset = (extra: object): DatasetInfo => ({
    id: "d", dims: [4, 4, 4], spacing: [1, 1, 1], bits: 8, bytes: 64, value_max: 255, default_preset: "bone",
    histogram: { bins: 2, range: [0, 255], counts: [1, 1] }, default_camera: { eye: [9, 9, 9], center: [0, 0, 0], up: [0, 0, 1], fov: 30 }, ...extra,
  });

  beforeEach(() => {
    page();
    vi.stubGlobal("fetch", async () => new Response("{}", { status: 404 }));
  });
  afterEach(() => vi.unstubAllGlobals());

  function tfPanel(): TfPanel {
    const tf = new TfPanel(new TfEditor(document.querySelector<HTMLCanvasElement>("#tf")!), () => {});
    tf.wire();
    return tf;
  }
  const options = () => [...document.querySelectorAll<HTMLOptionElement>("#preset option")].map((o) => o.value);
  const labelView = () => document.querySelector("#tf-panel")!.classList.contains("labels-view");
  const shading = () => document.querySelector<HTMLInputElement>("#shading")!;

  it("shows a label map's list and its presets, shaded, and sends its map", () => {
    const tf = tfPanel();
    tf.setDataset(dataset({ kind: "labels", labels: [0, 1, 2], default_preset: "labels" }), PRESETS);
    expect(labelView()).toBe(true);
    expect(options()).toEqual(["labels"]);
    expect(shading().checked).toBe(true);
    expect(tf.json()).toEqual({ opacity: [], color: [], labels: { "0": [...paletteColor(0), 0], "1": [1, 0, 0, 1], "2": [0, 1, 0, 1] } });
    expect(tf.json()).not.toHaveProperty("gradient_opacity");
    expect(tf.look()).toEqual({ preset: "labels", window: [0, 255] });
  });

  it("shows the curves again for a scalar dataset, without the labels presets", () => {
    const tf = tfPanel();
    tf.setDataset(dataset({ kind: "labels", labels: [1], default_preset: "labels" }), PRESETS);
    tf.setDataset(dataset({ kind: "scalar" }), PRESETS);
    expect(labelView()).toBe(false);
    expect(options()).toEqual(["bone"]);
    expect(shading().checked).toBe(false);
    expect(tf.json()).toEqual({ opacity: [[0, 0], [255, 1]], color: [[0, 0, 0, 0], [255, 1, 1, 1]] });
    expect(tf.json()).not.toHaveProperty("labels");
  });

  it("a label map whose default preset is not a labels one takes the first that is", () => {
    const tf = tfPanel();
    tf.setDataset(dataset({ labels: [1, 2] }), PRESETS); // a bare list, default_preset bone
    expect(document.querySelector<HTMLSelectElement>("#preset")!.value).toBe("labels");
    expect(tf.json().labels).toEqual({ "1": [1, 0, 0, 1], "2": [0, 1, 0, 1] });
  });
});

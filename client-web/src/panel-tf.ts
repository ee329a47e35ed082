// The Transfer function panel: the editor (tfeditor.ts), the colour map by preset placed by
// window and level, curves saved by name in the browser (localStorage), and the gradient-opacity
// curve (gradient-editor.ts), on or off. A label map gets the labels panel (panel-labels.ts) and
// its presets instead of the curve, the colour map and the gradient-opacity curve.
import type { DatasetInfo } from "./api";
import type { TfJson } from "./codec";
import { byId, checked, option } from "./dom";
import { fetchGradientHistogram, GradientEditor, gradientJson, type GradientJson } from "./gradient-editor";
import { labelIds, LabelsPanel, presetLabels, type LabelsJson } from "./panel-labels";
import { colourWindow, type Look } from "./slice-geometry";
import type { TfEditor, TfState } from "./tfeditor";

const SAVED = "rendasunder.transfer-functions";
const saved = (): Record<string, TfState> => JSON.parse(localStorage.getItem(SAVED) ?? "{}");

export class TfPanel {
  onChange = () => {};
  readonly gradient = new GradientEditor(byId<HTMLCanvasElement>("gradient-tf"));
  readonly labels = new LabelsPanel();
  private labelView = false; // the dataset is a label map
  private presets: Record<string, TfJson> = {}; // the dataset's kind's: scalar or labels
  private valueMax = 255;

  constructor(private readonly editor: TfEditor, private readonly toast: (m: string) => void) {}

  json(): TfJson & GradientJson & LabelsJson {
    if (this.labelView) return this.labels.json();
    return { ...this.editor.json(), ...gradientJson(this.gradient.state) };
  }

  // What the slice views colour by: the preset, over the values its colours span in the 3D view
  // (a label map's, over all its values).
  look(): Look {
    if (this.labelView) return { preset: this.editor.state.preset, window: [0, this.valueMax] };
    return { preset: this.editor.state.preset, window: colourWindow(this.json().color) };
  }

  wire(): void {
    this.editor.wire();
    this.editor.onChange = () => this.onChange();
    this.gradient.wire();
    this.gradient.onChange = () => this.onChange();
    byId("gradient").addEventListener("change", () => {
      this.gradient.state.on = checked("gradient");
      byId("gradient-tf").hidden = !this.gradient.state.on;
      this.gradient.draw();
      this.onChange();
    });
    this.labels.wire();
    this.labels.onChange = () => this.onChange();
    byId<HTMLSelectElement>("preset").addEventListener("change", (e) => {
      this.editor.state.preset = (e.target as HTMLSelectElement).value;
      if (this.labelView) this.labels.setPreset(presetLabels(this.presets[this.editor.state.preset]));
      this.changed();
    });
    for (const id of ["window", "level"] as const) {
      byId(id).addEventListener("input", (e) => {
        this.editor.state[id] = Math.max(0.01, Number((e.target as HTMLInputElement).value) / 100);
        this.changed();
      });
    }
    byId("tf-save").addEventListener("click", () => this.save());
    byId<HTMLSelectElement>("tf-saved").addEventListener("change", (e) => {
      const s = saved()[(e.target as HTMLSelectElement).value];
      if (s) {
        this.editor.load(s);
        byId<HTMLSelectElement>("preset").value = s.preset;
      }
    });
    this.listSaved();
  }

  // A new dataset: its histogram and presets, and its default preset's curve and colours; for a
  // label map, its labels in the labels preset's colours, shaded (its default).
  setDataset(d: DatasetInfo, presets: Record<string, TfJson>): void {
    const ids = labelIds(d);
    if ((ids !== null) !== this.labelView) byId<HTMLInputElement>("shading").checked = ids !== null;
    this.labelView = ids !== null;
    this.valueMax = d.value_max;
    byId("tf-panel").classList.toggle("labels-view", this.labelView);
    // Each kind's presets only: a label map's colours are no colour map, and the reverse.
    this.presets = Object.fromEntries(Object.entries(presets).filter(([, p]) => (presetLabels(p) !== null) === this.labelView));
    const names = Object.keys(this.presets);
    const preset = names.includes(d.default_preset) ? d.default_preset : names[0] ?? d.default_preset;
    const select = byId<HTMLSelectElement>("preset");
    select.replaceChildren(...names.map((p) => option(p)));
    select.value = preset;
    if (ids !== null) {
      this.editor.state = { opacity: [[0, 0]], preset, window: 1, level: 0.5 }; // only its name is used: the link's
      this.labels.setDataset(ids, presetLabels(this.presets[preset]));
      return;
    }
    this.editor.setData(d.histogram.counts, d.value_max, this.presets);
    this.editor.state = { opacity: this.presets[preset]?.opacity ?? [[0, 0], [d.value_max, 1]], preset, window: 1, level: 0.5 };
    this.editor.draw();
    fetchGradientHistogram(d.id).then((h) => {
      this.gradient.setHistogram(h);
      if (this.gradient.state.on) this.onChange(); // the new dataset's curve
    }).catch((e) => this.toast(`no gradient histogram for ${d.id}: ${e.message}`));
  }

  private changed(): void {
    this.editor.draw();
    this.onChange();
  }

  private save(): void {
    const name = byId<HTMLInputElement>("tf-name").value.trim();
    if (!name) return this.toast("give the transfer function a name");
    localStorage.setItem(SAVED, JSON.stringify({ ...saved(), [name]: this.editor.state }));
    this.listSaved();
  }

  private listSaved(): void {
    byId("tf-saved").replaceChildren(option("", "load…"), ...Object.keys(saved()).map((n) => option(n)));
  }
}

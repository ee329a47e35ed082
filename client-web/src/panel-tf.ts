// The Transfer function panel: the editor (tfeditor.ts), the colour map by preset placed by
// window and level, curves saved by name in the browser (localStorage), and the gradient-opacity
// curve (gradient-editor.ts), on or off.
import type { DatasetInfo } from "./api";
import type { TfJson } from "./codec";
import { byId, checked, option } from "./dom";
import { fetchGradientHistogram, GradientEditor, gradientJson, type GradientJson } from "./gradient-editor";
import { colourWindow, type Look } from "./slice-geometry";
import type { TfEditor, TfState } from "./tfeditor";

const SAVED = "rendasunder.transfer-functions";
const saved = (): Record<string, TfState> => JSON.parse(localStorage.getItem(SAVED) ?? "{}");

export class TfPanel {
  onChange = () => {};
  readonly gradient = new GradientEditor(byId<HTMLCanvasElement>("gradient-tf"));

  constructor(private readonly editor: TfEditor, private readonly toast: (m: string) => void) {}

  json(): TfJson & GradientJson {
    return { ...this.editor.json(), ...gradientJson(this.gradient.state) };
  }

  // What the slice views colour by: the preset, over the values its colours span in the 3D view.
  look(): Look {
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
    byId<HTMLSelectElement>("preset").addEventListener("change", (e) => {
      this.editor.state.preset = (e.target as HTMLSelectElement).value;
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

  // A new dataset: its histogram and presets, and its default preset's curve and colours.
  setDataset(d: DatasetInfo, presets: Record<string, TfJson>): void {
    const select = byId<HTMLSelectElement>("preset");
    select.replaceChildren(...Object.keys(presets).map((p) => option(p)));
    select.value = d.default_preset;
    this.editor.setData(d.histogram.counts, d.value_max, presets);
    this.editor.state = { opacity: presets[d.default_preset].opacity, preset: d.default_preset, window: 1, level: 0.5 };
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

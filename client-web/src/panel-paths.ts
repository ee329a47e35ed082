// The Flight paths panel: record a flight and save it by name; list the saved paths and the
// built-in tours, rename and delete saved ones; select one, then play, pause, seek and loop it
// (the gateway plays it and drives the camera).
import * as api from "./api";
import { byId, button, checked, element, numberIn } from "./dom";
import { FlightPathControl_Action as Action } from "./gen/rendasunder/v1/session_pb";
import { Recorder } from "./paths";
import type { Session } from "./session";
import type { Viewer } from "./viewer";

export class PathsPanel {
  selected: api.PathSummary | null = null;
  private playing = false;
  private recording = false;
  private readonly recorder = new Recorder(10);

  constructor(private readonly session: Session, private readonly viewer: Viewer, private readonly toast: (m: string) => void) {}

  wire(): void {
    byId("play").addEventListener("click", () => this.playOrPause());
    byId("seek").addEventListener("input", () => this.seek());
    byId("record").addEventListener("click", () => this.recordOrSave());
  }

  async list(): Promise<void> {
    const all = await api.paths();
    byId("paths").replaceChildren(...all.map((p) => this.row(p)));
  }

  // What the gateway says of the playback (or, with only `playing`, that it stopped).
  playback(playing: boolean, timeS = 0, durationS = this.selected?.duration ?? 0): void {
    this.playing = playing;
    byId("play").textContent = playing ? "❚❚" : "▶";
    byId<HTMLInputElement>("seek").value = String(durationS ? Math.round((1000 * timeS) / durationS) : 0);
    byId("play-state").textContent = this.selected ? `${timeS.toFixed(1)} / ${durationS.toFixed(1)} s` : "";
  }

  // On each animation frame: the camera, while a flight is being recorded.
  record(now: number): void {
    if (this.recording) this.recorder.add(now, this.viewer.cam);
  }

  private row(p: api.PathSummary): HTMLLIElement {
    const li = element("li", "", this.selected?.id === p.id ? "selected" : "");
    li.dataset.id = p.id;
    li.appendChild(element("span", `${p.name} · ${p.duration.toFixed(1)} s${p.builtin ? " · built in" : ""}`));
    li.addEventListener("click", () => this.select(p));
    if (!p.builtin) {
      li.append(
        button("rename", async () => {
          const name = prompt("new name", p.name);
          if (name) await api.renamePath(p.id, name).catch((e) => this.toast(e.message));
          this.list();
        }),
        button("delete", async () => {
          await api.deletePath(p.id).catch((e) => this.toast(e.message));
          if (this.selected?.id === p.id) this.selected = null;
          this.list();
        }),
      );
    }
    return li;
  }

  private select(p: api.PathSummary): void {
    this.selected = p;
    for (const li of byId("paths").children) li.classList.toggle("selected", (li as HTMLElement).dataset.id === p.id);
    for (const id of ["play", "seek", "render-video"]) byId<HTMLButtonElement>(id).disabled = false;
    this.playback(false, 0, p.duration);
  }

  // The seek slider's time, in seconds of the selected path.
  private seekTime(path: api.PathSummary): number {
    return (numberIn("seek") / 1000) * path.duration;
  }

  private playOrPause(): void {
    const p = this.selected;
    if (!p) return;
    if (this.playing) return this.session.control({ action: Action.PAUSE }, false);
    const t = this.seekTime(p);
    this.session.control({ action: Action.PLAY, path: p.id, loop: checked("loop"), timeS: t >= p.duration ? 0 : t }, true);
  }

  private seek(): void {
    const p = this.selected;
    if (!p) return;
    const t = this.seekTime(p);
    if (!this.playing) this.session.control({ action: Action.PLAY, path: p.id, timeS: t }, true);
    this.session.control({ action: this.playing ? Action.SEEK : Action.PAUSE, timeS: t }, true);
  }

  private async recordOrSave(): Promise<void> {
    if (!this.recording) {
      this.recording = true;
      this.recorder.begin(performance.now(), this.viewer.cam);
      byId("record").textContent = "■ stop";
      byId("rec-state").textContent = "recording…";
      return;
    }
    this.recording = false;
    const keyframes = this.recorder.end(performance.now(), this.viewer.cam);
    byId("record").textContent = "● record";
    byId("rec-state").textContent = "";
    const seconds = keyframes[keyframes.length - 1].t.toFixed(1);
    const name = prompt(`save the ${seconds} s flight as`, `flight ${new Date().toLocaleTimeString()}`);
    const dataset = this.session.dataset;
    if (!name || !dataset) return;
    try {
      const saved = await api.savePath(name, dataset.id, keyframes);
      await this.list();
      this.select(saved);
    } catch (e) {
      this.toast((e as Error).message);
    }
  }
}

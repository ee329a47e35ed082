// The offline render of the selected flight path ("render video"): an 800x600 MP4 and a ZIP of
// PNGs made by the gateway, with a progress bar, a cancel button, and the links when done (which
// carry the page's token: panel-jobs-save.ts).
import * as api from "./api";
import type { TfJson } from "./codec";
import { byId, checked } from "./dom";
import { outputLink } from "./panel-jobs-save";
import type { PathsPanel } from "./panel-paths";
import type { Session } from "./session";

const POLL_MS = 500;

const pending = (j: api.Job): boolean => j.status === "running" || j.status === "queued";

export class JobsPanel {
  private id = ""; // the job started last

  constructor(
    private readonly session: Session,
    private readonly paths: PathsPanel,
    private readonly tf: () => TfJson,
    private readonly toast: (m: string) => void,
  ) {}

  wire(): void {
    byId("render-video").addEventListener("click", () => this.start());
    byId("job-cancel").addEventListener("click", () => {
      if (!this.id) return;
      // DELETE /jobs/{id}: the gateway stops the job and removes it, frames and all.
      api.cancelJob(this.id).then(() => {
        this.id = "";
        byId("job-progress").hidden = byId("job-cancel").hidden = true;
        byId("job-links").textContent = "cancelled";
      }, (e) => this.toast(e.message));
    });
  }

  private async start(): Promise<void> {
    const path = this.paths.selected, dataset = this.session.dataset;
    if (!path || !dataset) return;
    try {
      const j = await api.startJob({ path: path.id, dataset: dataset.id, width: 800, height: 600, fps: 30, tf: this.tf(),
        settings: { shading: checked("shading") } });
      this.id = j.id;
      this.poll();
    } catch (e) {
      this.toast((e as Error).message);
    }
  }

  private async poll(): Promise<void> {
    if (!this.id) return;
    const j = await api.job(this.id).catch(() => null);
    const bar = byId<HTMLProgressElement>("job-progress");
    bar.hidden = byId("job-cancel").hidden = !j || !pending(j);
    if (!j) return;
    bar.value = j.progress;
    const links = byId("job-links");
    if (j.status === "done") {
      links.replaceChildren(outputLink(j.mp4 ?? "", "MP4", `${j.id}.mp4`, api.token, this.toast), " ",
        outputLink(j.zip ?? "", "ZIP", `${j.id}.zip`, api.token, this.toast));
    } else links.textContent = pending(j) ? `${j.done}/${j.total}` : j.status + (j.error ? `: ${j.error}` : "");
    if (pending(j)) setTimeout(() => this.poll(), POLL_MS);
  }
}

// The Dataset panel: the dataset chooser, the six standard views, and the view's switches
// (shading, bounding box, worker tint). A dataset comes from the gateway with its first view and
// preset (default_camera, default_preset) and its anatomical orientation, if it has one; the
// session says hello for it once its view and transfer function are set.
import * as api from "./api";
import {
  axisLabels, isOrientation, length, STANDARD_VIEWS, standardView, sub, viewLabel, volumeBox,
} from "./camera";
import { byId, option } from "./dom";
import type { Frames } from "./frames";
import type { Tint } from "./hud";
import type { TfPanel } from "./panel-tf";
import type { Session } from "./session";
import type { Viewer } from "./viewer";

export interface DatasetParts {
  session: Session;
  viewer: Viewer;
  tf: TfPanel;
  frames: Frames;
  tint: Tint;
  toast: (m: string) => void;
}

// The gateway's orientation code of a dataset ("RAS"...), or null: its own axes.
export function orientation(d: api.DatasetInfo | null): string | null {
  const code = (d as { orientation?: unknown } | null)?.orientation;
  return isOrientation(code) ? code : null;
}

// The standard views' buttons and the gizmo's letters, for the dataset's orientation.
export function showOrientation(code: string | null, viewer: Viewer): void {
  for (const view of STANDARD_VIEWS) {
    const button = byId<HTMLButtonElement>(`view-${view}`);
    button.textContent = viewLabel(code, view);
    button.title = code ? `${view} view` : `view from ${viewLabel(code, view)}`;
  }
  viewer.setAxisLabels(axisLabels(code));
}

// The dataset `id`, or the first one when the gateway has no `id`.
export async function chooseDataset(id: string, parts: DatasetParts): Promise<void> {
  const { session, viewer, tf, toast } = parts;
  const all = await api.datasets();
  const d = all.find((x) => x.id === id) ?? all[0];
  if (!d) return toast("the gateway has no datasets");
  const select = byId<HTMLSelectElement>("dataset");
  select.replaceChildren(...all.map((x) => option(x.id, `${x.id} (${x.dims.join("×")})`)));
  select.value = d.id;
  const presets = await api.presets(d.bits);
  tf.setDataset(d, presets);
  session.dataset = d;
  session.box = volumeBox(d.dims, d.spacing);
  viewer.setVolume(session.box);
  viewer.cam = d.default_camera;
  showOrientation(orientation(d), viewer);
  session.hello();
}

export function wireDatasetPanel(parts: DatasetParts): void {
  const { session, viewer, frames, tint, toast } = parts;
  byId("dataset").addEventListener("change", (e) =>
    chooseDataset((e.target as HTMLSelectElement).value, parts).catch((err) => toast(err.message)));
  for (const view of STANDARD_VIEWS) {
    byId(`view-${view}`).addEventListener("click", () => {
      if (!session.box) return;
      const c = viewer.cam; // the same distance and field of view, from that side
      viewer.cam = standardView(session.box, orientation(session.dataset), view, length(sub(c.eye, c.center)), c.fov);
      session.rested();
    });
  }
  byId("shading").addEventListener("change", () => session.sendSettings());
  byId("lossless").addEventListener("change", () => session.sendSettings());
  byId("tint").addEventListener("change", () => frames.last && tint.draw(frames.last));
  byId("box").addEventListener("change", (e) => {
    viewer.showBox = (e.target as HTMLInputElement).checked;
    viewer.dirty = true;
  });
}

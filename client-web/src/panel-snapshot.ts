// The Snapshot panel: a full-quality PNG of the current view at the size asked for, downloaded.
import * as api from "./api";
import type { TfJson } from "./codec";
import { byId, checked, numberIn } from "./dom";
import type { Session } from "./session";
import type { Viewer } from "./viewer";

export function wireSnapshot(session: Session, viewer: Viewer, tf: () => TfJson, toast: (m: string) => void): void {
  byId("snapshot").addEventListener("click", async () => {
    const dataset = session.dataset;
    if (!dataset) return;
    try {
      const blob = await api.snapshot(dataset.id, {
        camera: viewer.cam, tf: tf(), format: "png",
        width: numberIn("snap-w"), height: numberIn("snap-h"), shading: checked("shading"),
      });
      const a = document.createElement("a");
      a.href = URL.createObjectURL(blob);
      a.download = `${dataset.id}.png`;
      a.click();
      setTimeout(() => URL.revokeObjectURL(a.href), 10000);
    } catch (e) {
      toast((e as Error).message);
    }
  });
}

// window.rendasunder, for tests, benchmarks (bench/client.py) and the console: the user's camera,
// the frames shown and the last one's figures, the connection's state, and the camera-to-photon
// samples (an array the benchmark empties in place).
import type { Frames } from "./frames";
import type { Hud } from "./hud";
import type { Session } from "./session";
import type { Viewer } from "./viewer";

export function installProbe(viewer: Viewer, hud: Hud, session: Session, frames: Frames): void {
  const probe = {
    get camera() { return viewer.cam; },
    get frames() { return hud.frames; },
    get last() { return hud.last; },
    get state() { return session.state; },
    samples: frames.samples,
  };
  (window as unknown as { rendasunder: typeof probe }).rendasunder = probe;
}

// The page, wired: the session with the gateway, the view, the input and the panels. Each part is
// an object made here and handed to the parts that use it; nothing listens until start() runs,
// and the session's events reach frames and paths only once the socket opens, after start().
import { Clip } from "./clip";
import { byId, checked } from "./dom";
import { Frames } from "./frames";
import { wireHelp } from "./help";
import { Hud, showState, Tint, toaster } from "./hud";
import { Input } from "./input";
import { Loop } from "./loop";
import { chooseDataset, wireDatasetPanel } from "./panel-dataset";
import { JobsPanel } from "./panel-jobs";
import { PathsPanel } from "./panel-paths";
import { wireSnapshot } from "./panel-snapshot";
import { TfPanel } from "./panel-tf";
import { installProbe } from "./probe";
import { Session } from "./session";
import { TfEditor } from "./tfeditor";
import { Viewer } from "./viewer";

function start(): void {
  const viewer = new Viewer(byId("viewport"));
  const toast = toaster(byId("toasts"));
  const hud = new Hud(byId("hud"));
  const tint = new Tint(byId<HTMLCanvasElement>("tint-layer"), () => checked("tint"));
  const input = new Input(viewer, byId("mode"));
  const tf = new TfPanel(new TfEditor(byId<HTMLCanvasElement>("tf")), toast);
  const clip = new Clip(viewer, () => session.box, () => !input.flyMode);
  const scene = { tf: () => tf.json(), settings: () => ({ shading: checked("shading"), clip: clip.proto() }) };
  const session: Session = new Session(viewer, scene, {
    state: (s) => showState(byId("status"), s),
    frame: (f) => frames.receive(f),
    restarted: () => frames.restart(),
    playback: (playing, timeS, durationS) => paths.playback(playing, timeS, durationS),
    error: toast,
  });
  const frames = new Frames({ viewer, hud, tint, shown: (f, camera) => session.shown(f, camera), toast });
  const paths = new PathsPanel(session, viewer, toast);
  const loop = new Loop({ viewer, input, session, paths, frames, hud });
  const datasetParts = { session, viewer, tf, frames, tint, toast };

  tf.onChange = () => session.sendTf();
  clip.onChange = () => session.sendSettings();
  tf.wire();
  clip.wire();
  paths.wire();
  new JobsPanel(session, paths, () => tf.json(), toast).wire();
  wireSnapshot(session, viewer, () => tf.json(), toast);
  wireDatasetPanel(datasetParts);
  input.wire({ ...wireHelp(), "toggle-fly": () => input.setFlyMode(!input.flyMode) }, () => loop.steered());
  window.addEventListener("resize", () => session.resized());
  installProbe(viewer, hud, session, frames);

  session.start();
  chooseDataset(new URLSearchParams(location.search).get("dataset") ?? "", datasetParts)
    .then(() => paths.list())
    .catch((e) => toast(`cannot reach the gateway: ${e.message}`));
  loop.start();
}

start();

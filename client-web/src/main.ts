// The page, wired: the session with the gateway, the view, the input and the panels. Each part is
// an object made here and handed to the parts that use it; nothing listens until start() runs,
// and the session's events reach frames and paths only once the socket opens, after start().
import { Clip } from "./clip";
import { ClipBox } from "./clip-box";
import { byId, checked } from "./dom";
import { Frames } from "./frames";
import { wireHelp } from "./help";
import { Hud, showState, Tint, toaster } from "./hud";
import { Input } from "./input";
import { isLayout, Layout } from "./layout";
import { Loop } from "./loop";
import { chooseDataset, wireDatasetPanel } from "./panel-dataset";
import { JobsPanel } from "./panel-jobs";
import { PathsPanel } from "./panel-paths";
import { SharePanel } from "./panel-share";
import { wireSnapshot } from "./panel-snapshot";
import { TfPanel } from "./panel-tf";
import { PanelToggle } from "./panel-toggle";
import { installProbe } from "./probe";
import { Session } from "./session";
import { SliceViews } from "./slice-view";
import { TfEditor } from "./tfeditor";
import { Viewer } from "./viewer";

function start(): void {
  const viewer = new Viewer(byId("viewport"));
  const toast = toaster(byId("toasts"));
  const hud = new Hud(byId("hud"));
  const tint = new Tint(byId<HTMLCanvasElement>("tint-layer"), () => checked("tint"));
  const input = new Input(viewer, byId("mode"));
  const editor = new TfEditor(byId<HTMLCanvasElement>("tf"));
  const tf = new TfPanel(editor, toast);
  const clip = new Clip(viewer, () => session.box, () => !input.flyMode);
  const clipBox = new ClipBox(viewer, () => session.box, () => !input.flyMode);
  const scene = { tf: () => tf.json(), settings: () => ({ shading: checked("shading"), lossless: checked("lossless"), clip: clip.proto(), clipBox: clipBox.proto(), mode: share.renderMode() }) };
  const session: Session = new Session(viewer, scene, {
    state: (s) => showState(byId("status"), s),
    frame: (f) => frames.receive(f),
    restarted: () => frames.restart(),
    playback: (playing, timeS, durationS) => paths.playback(playing, timeS, durationS),
    error: toast,
    share: (s) => share.shared(s),
    watching: (info) => share.watching(info),
  });
  const share = new SharePanel({ session, viewer, editor, clip, clipBox, gradient: tf.gradient, labels: tf.labels, hud, toast });
  const frames = new Frames({ viewer, hud, tint, shown: (f, camera) => session.shown(f, camera), toast });
  const paths = new PathsPanel(session, viewer, toast);
  const loop = new Loop({ viewer, input, session, paths, frames, hud });
  const datasetParts = { session, viewer, tf, frames, tint, toast };
  const slices = new SliceViews(byId("slices"), viewer,
    { dataset: () => session.dataset, look: () => tf.look(), planes: () => checked("slice-planes"), toast });
  const layout = new Layout({ select: byId<HTMLSelectElement>("layout"), resized: () => session.resized(), slices });

  tf.onChange = () => {
    session.sendTf();
    slices.refresh();
  };
  clip.onChange = () => session.sendSettings();
  clipBox.onChange = () => session.sendSettings();
  tf.wire();
  clip.wire();
  clipBox.wire();
  paths.wire();
  slices.wire();
  layout.wire();
  share.layout = {
    get: () => layout.name,
    set: (name) => {
      if (isLayout(name)) layout.name = name;
    },
  };
  layout.onChange = () => session.onSent(); // the page's link follows the layout too
  byId("slice-planes").addEventListener("change", () => slices.refresh());
  share.wire();
  session.beforeHello = () => share.restore();
  new JobsPanel(session, paths, () => tf.json(), toast).wire();
  wireSnapshot(session, viewer, () => tf.json(), toast);
  wireDatasetPanel(datasetParts);
  new PanelToggle(byId("panel"), byId("panel-toggle")).wire();
  input.wire({ ...wireHelp(), "toggle-fly": () => input.setFlyMode(!input.flyMode) }, () => loop.steered());
  window.addEventListener("resize", () => session.resized());
  installProbe(viewer, hud, session, frames);

  const linked = share.begin(); // before the socket opens: a watch link watches instead of driving
  session.start();
  if (!session.watchToken) {
    linked.then((dataset) => chooseDataset(dataset || (new URLSearchParams(location.search).get("dataset") ?? ""), datasetParts))
      .then(() => paths.list())
      .catch((e) => toast(`cannot reach the gateway: ${e.message}`));
  }
  loop.start();
  slices.start();
}

start();

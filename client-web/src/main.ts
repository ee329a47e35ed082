// The page: one live session with the gateway, the view, and the panels around it.
import * as api from "./api";
import { add, Box, Cam, centre, dot, fly, halfDiagonal, isStill, length, Motion, orbitCamera, still, sub, V3, valid, volumeBox } from "./camera";
import { cameraFromProto, cameraToProto, tfToProto } from "./codec";
import { Connection, State } from "./connection";
import type { Frame, ServerMessage } from "./gen/rendasunder/v1/session_pb";
import { FlightPathControl_Action as Action } from "./gen/rendasunder/v1/session_pb";
import { firstPad, motionFromPad, STANDARD_MAPPING } from "./gamepad";
import { Recorder } from "./paths";
import { TfEditor, TfState } from "./tfeditor";
import { Viewer } from "./viewer";

const $ = <T extends HTMLElement>(id: string) => document.getElementById(id) as T;

const viewer = new Viewer($("viewport"));
const tf = new TfEditor($<HTMLCanvasElement>("tf"));
let dataset: api.DatasetInfo | null = null;
let box: Box | null = null; // the dataset's, in world units
let sequence = 0n;
let flyMode = false;
let serverDriven = false; // the camera follows a flight path the gateway plays
let applyingServerCamera = false;
const keys = new Set<string>();
const recorder = new Recorder(10);
let recording = false;
let selectedPath: api.PathSummary | null = null;
let playing = false;

// -- the session ------------------------------------------------------------------------------

const connection = new Connection(hello, onMessage, onState);
const probe = {
  // For tests and the console: the camera, the last frame's figures and the connection.
  get camera() { return viewer.cam; },
  get frames() { return hud.frames; },
  get last() { return hud.last; },
  get state() { return connection.state; },
  // Per frame on screen: camera sent to frame drawn (input to photon), decode and draw times.
  samples: [] as { latencyMs: number; decodeMs: number; drawMs: number; bytes: number }[],
};
(window as unknown as { rendasunder: typeof probe }).rendasunder = probe;
let unseen: { clientTimeMs: number; decodeMs: number; bytes: number } | null = null; // shown, not drawn yet

function hello(): void {
  if (!dataset) return;
  const { width, height } = viewer.resize();
  connection.send({ case: "hello", value: { dataset: dataset.id, width, height, camera: cameraToProto(viewer.cam) } });
  sendTf();
  sendSettings();
}

function onState(s: State): void {
  const el = $("status");
  el.dataset.state = s;
  el.textContent = s === "connected" ? "connected" : s === "reconnecting" ? "reconnecting…" : "connecting…";
}

function sendCamera(moving: boolean): void {
  const cam = viewer.cam;
  if (applyingServerCamera || !valid(cam)) return;
  sequence += 1n;
  connection.send({
    case: "camera",
    value: { camera: cameraToProto(cam), moving, sequence, clientTimeMs: performance.now() },
  });
}

function sendTf(): void {
  connection.send({ case: "transferFunction", value: { body: tfToProto(tf.json()) } });
}

function sendSettings(): void {
  connection.send({ case: "settings", value: { shading: $<HTMLInputElement>("shading").checked, clip: clipProto() } });
}

// The clip plane: facing the camera when turned on (or on "⟂ view"), cutting away the near side,
// at a depth from the volume's centre in half diagonals.
let clipNormal: [number, number, number] | null = null;
function clipOffset(): number {
  if (!box || !clipNormal) return 0;
  const depth = Number($<HTMLInputElement>("clip-depth").value) / 100;
  return dot(clipNormal, centre(box)) + depth * halfDiagonal(box);
}
function clipProto() {
  const n = clipNormal ?? [0, 0, 0];
  return { normal: { x: n[0], y: n[1], z: n[2] }, offset: clipOffset() };
}
function updateClip(face = false): void {
  if (!box) return;
  const on = $<HTMLInputElement>("clip").checked;
  if (on && (face || !clipNormal)) {
    const f = sub(viewer.cam.center, viewer.cam.eye), n = length(f);
    clipNormal = [-f[0] / n, -f[1] / n, -f[2] / n];
  }
  if (!on) clipNormal = null;
  viewer.setClip(clipNormal, clipOffset(), box);
  sendSettings();
}
$<HTMLInputElement>("clip").addEventListener("change", () => updateClip());
$<HTMLInputElement>("clip-depth").addEventListener("input", () => updateClip());
$("clip-face").addEventListener("click", () => {
  $<HTMLInputElement>("clip").checked = true;
  updateClip(true);
});
// Alt-drag on the view moves the plane along its normal.
let clipDrag: { y: number; depth: number } | null = null;
$("viewport").addEventListener("pointerdown", (e) => {
  if (!e.altKey || !clipNormal) return;
  clipDrag = { y: e.clientY, depth: Number($<HTMLInputElement>("clip-depth").value) };
  viewer.controls.enabled = false;
}, { capture: true });
window.addEventListener("pointermove", (e) => {
  if (!clipDrag) return;
  const depth = Math.max(-100, Math.min(100, clipDrag.depth + (clipDrag.y - e.clientY) / 2));
  $<HTMLInputElement>("clip-depth").value = String(Math.round(depth));
  updateClip();
});
window.addEventListener("pointerup", () => {
  if (!clipDrag) return;
  clipDrag = null;
  viewer.controls.enabled = !flyMode;
});

let decoding = Promise.resolve();
function onMessage(m: ServerMessage): void {
  switch (m.body.case) {
    case "frame": {
      const f = m.body.value;
      // Decode in order, draw the newest: a frame decoded late never replaces a newer one.
      decoding = decoding.then(() => showFrame(f)).catch((e) => toast(String(e)));
      break;
    }
    case "error":
      toast(m.body.value.message);
      break;
    case "playback":
      playbackState(m.body.value.playing, m.body.value.timeS, m.body.value.durationS);
      break;
    case "sessionInfo":
      // A new session (after a reconnect) numbers its frames from 1 again.
      decoding = decoding.then(() => { shownSequence = 0n; });
      break;
    case "pong":
    case undefined:
      break;
  }
}

let shownSequence = 0n;
let lastFrame: Frame | null = null;
async function showFrame(f: Frame): Promise<void> {
  if (f.sequence <= shownSequence) return;
  const t0 = performance.now();
  // WebGL ignores a texture's flipY for ImageBitmaps: flip while decoding (rows go top down).
  const bitmap = await createImageBitmap(new Blob([f.image as BlobPart], { type: f.format === 2 ? "image/png" : "image/jpeg" }),
                                         { imageOrientation: "flipY" });
  if (f.sequence <= shownSequence) return bitmap.close();
  shownSequence = f.sequence;
  const shown = f.camera ? cameraFromProto(f.camera) : viewer.cam;
  viewer.showFrame(bitmap, shown);
  if (f.playback && serverDriven) {
    applyingServerCamera = true;
    viewer.cam = shown;
    applyingServerCamera = false;
    playbackState(f.playback.playing, f.playback.timeS, f.playback.durationS);
  }
  lastFrame = f;
  if (f.cameraSequence) unseen = { clientTimeMs: f.clientTimeMs, decodeMs: performance.now() - t0, bytes: f.image.length };
  drawTint(f);
  hud.frame(f, performance.now() - t0);
}

// The thesis' cover picture: each brick's screen footprint tinted by the worker that rendered it,
// drawn back to front so nearer bricks' tints lie on top.
const WORKER_COLOURS = ["#e6194b", "#3cb44b", "#4363d8", "#f58231", "#911eb4", "#42d4f4", "#f032e6", "#bfef45"];
function drawTint(f: Frame): void {
  const layer = $<HTMLCanvasElement>("tint-layer");
  const g = layer.getContext("2d");
  if (!g) return;
  layer.width = layer.clientWidth;
  layer.height = layer.clientHeight;
  g.clearRect(0, 0, layer.width, layer.height);
  if (!$<HTMLInputElement>("tint").checked || !f.stats) return;
  const sx = layer.width / f.width, sy = layer.height / f.height;
  g.globalAlpha = 0.18;
  for (const b of [...f.stats.footprints].reverse()) {
    const r = b.rect;
    if (!r) continue;
    g.fillStyle = WORKER_COLOURS[b.worker % WORKER_COLOURS.length];
    g.fillRect(r.x0 * sx, r.y0 * sy, (r.x1 - r.x0) * sx, (r.y1 - r.y0) * sy);
  }
}

// -- the loop: keys, gamepad, recording, drawing ----------------------------------------------

let lastTick = performance.now();
function tick(now: number): void {
  const dt = Math.min(0.1, (now - lastTick) / 1000);
  lastTick = now;
  const motion = keyboardMotion();
  const pad = firstPad();
  if (pad) {
    const p = motionFromPad(pad);
    for (const k of Object.keys(motion) as (keyof Motion)[]) motion[k] = Math.max(-1, Math.min(1, motion[k] + p[k]));
  }
  if (!isStill(motion) && box) {
    const speed = 0.5 * halfDiagonal(box) * (keys.has("Shift") ? 4 : 1); // a quarter diagonal a second
    viewer.cam = fly(viewer.cam, motion, dt, speed);
    moved();
  } else if (flyingWith) {
    flyingWith = false;
    sendCamera(false);
  }
  if (recording) recorder.add(now, viewer.cam);
  // Draw only when something changed: on a software-rendered browser a full-screen redraw every
  // animation frame takes the CPU the frames need.
  const drawStart = performance.now();
  if (viewer.dirty) viewer.draw();
  if (unseen) {
    const end = performance.now();
    probe.samples.push({ latencyMs: end - unseen.clientTimeMs, decodeMs: unseen.decodeMs, drawMs: end - drawStart, bytes: unseen.bytes });
    if (probe.samples.length > 5000) probe.samples.splice(0, 1000);
    unseen = null;
  }
  hud.draw(now);
  requestAnimationFrame(tick);
}
let flyingWith = false;
function moved(): void {
  flyingWith = true;
  stopFollowing();
  sendCamera(true);
}

function keyboardMotion(): Motion {
  const m = still();
  const k = (...names: string[]) => names.some((n) => keys.has(n));
  if (flyMode) {
    m.forward = +k("w", "W", "ArrowUp") - +k("s", "S", "ArrowDown");
    m.strafeX = +k("d", "D") - +k("a", "A");
    m.strafeY = +k("e", "E") - +k("q", "Q");
    m.yaw = +k("ArrowRight") - +k("ArrowLeft");
  }
  return m;
}

function stopFollowing(): void {
  if (serverDriven) {
    serverDriven = false;
    playbackState(false);
  }
}

viewer.onChange = () => {
  if (applyingServerCamera) return;
  stopFollowing();
  sendCamera(true);
};
viewer.onEnd = () => sendCamera(false);

window.addEventListener("resize", () => {
  const { width, height } = viewer.resize();
  connection.send({ case: "viewport", value: { width, height } });
});

window.addEventListener("keydown", (e) => {
  if ((e.target as HTMLElement).tagName === "INPUT" && (e.target as HTMLInputElement).type !== "range") return;
  if (e.key === "?" || (e.key === "Escape" && !$("help").hidden)) {
    $("help").hidden = !$("help").hidden;
    return;
  }
  if (e.key === "f" || e.key === "F") return setFlyMode(!flyMode);
  keys.add(e.key);
});
window.addEventListener("keyup", (e) => {
  keys.delete(e.key);
  keys.delete(e.key.toLowerCase());
  keys.delete(e.key.toUpperCase());
});
window.addEventListener("blur", () => keys.clear());

function setFlyMode(on: boolean): void {
  flyMode = on;
  viewer.orbit(!on);
  $("mode").textContent = on ? "fly" : "orbit";
}

// Mouse look in fly mode, with pointer lock.
$("viewport").addEventListener("click", () => {
  if (flyMode && document.pointerLockElement !== viewer.renderer.domElement) {
    viewer.renderer.domElement.requestPointerLock?.();
  }
});
document.addEventListener("mousemove", (e) => {
  if (!flyMode || document.pointerLockElement !== viewer.renderer.domElement) return;
  const look = { ...still(), yaw: e.movementX * 0.05, pitch: -e.movementY * 0.05 };
  viewer.cam = fly(viewer.cam, look, 1 / 30, 0);
  moved();
});

// -- heads-up display -------------------------------------------------------------------------

const hud = {
  frames: 0,
  last: null as null | { level: number; scale: number; width: number; height: number; refined: boolean; bytes: number },
  times: [] as number[],
  latency: 0,
  html: "",
  frame(f: Frame, decodeMs: number): void {
    this.frames++;
    this.times.push(performance.now());
    if (f.cameraSequence) this.latency = performance.now() - f.clientTimeMs;
    this.last = { level: f.resolutionLevel, scale: f.scale, width: f.width, height: f.height, refined: f.refined, bytes: f.image.length };
    const s = f.stats;
    const workers = s?.workers ?? [];
    const max = Math.max(1e-9, ...workers.map((w) => w.projectMs));
    this.html =
      `${f.width}×${f.height} · level ${f.resolutionLevel}${f.refined ? " · refined" : ""}<br>` +
      `${(f.image.length / 1024).toFixed(1)} kB · render ${f.renderMs.toFixed(0)} ms · decode ${decodeMs.toFixed(1)} ms<br>` +
      `balance ${(s?.measuredBalance ?? 1).toFixed(2)}` +
      workers.map((w) => `<div>worker ${w.worker}: ${w.projectMs.toFixed(1)} ms</div>` +
        `<div class="bar" style="width:${(100 * w.projectMs) / max}%;background:${WORKER_COLOURS[w.worker % WORKER_COLOURS.length]}"></div>`).join("");
  },
  draw(now: number): void {
    this.times = this.times.filter((t) => now - t < 1000);
    $("hud").innerHTML = `${this.times.length} fps · latency ${this.latency.toFixed(0)} ms<br>${this.html}`;
  },
};

function toast(message: string): void {
  const el = document.createElement("div");
  el.textContent = message;
  $("toasts").appendChild(el);
  setTimeout(() => el.remove(), 6000);
}

// -- datasets and transfer functions ----------------------------------------------------------

async function chooseDataset(id: string): Promise<void> {
  const all = await api.datasets();
  const d = all.find((x) => x.id === id) ?? all[0];
  if (!d) return toast("the gateway has no datasets");
  dataset = d;
  const select = $<HTMLSelectElement>("dataset");
  select.innerHTML = all.map((x) => `<option value="${x.id}">${x.id} (${x.dims.join("×")})</option>`).join("");
  select.value = d.id;
  box = volumeBox(d.dims, d.spacing);
  viewer.setVolume(box);
  // The first view: azimuth 30, elevation 20 (CT: z up).
  const ct = /ct/i.test(d.id);
  const presets = await api.presets(d.bits);
  $<HTMLSelectElement>("preset").innerHTML = Object.keys(presets).map((p) => `<option>${p}</option>`).join("");
  const preset = ct ? "bone" : "grayscale";
  $<HTMLSelectElement>("preset").value = preset;
  tf.setData(d.histogram.counts, d.value_max, presets);
  tf.state = { opacity: presets[preset].opacity, preset, window: 1, level: 0.5 };
  tf.draw();
  viewer.cam = defaultCamera(box, ct);
  hello();
}

// The CLI's default orbit (azimuth 30, elevation 20, 3 half diagonals); for a z-up volume such as
// a CT, the same view with y and z exchanged.
function defaultCamera(b: Box, zUp: boolean): Cam {
  const c = orbitCamera(b, 30, 20, 3);
  if (!zUp) return { ...c, up: [0, 1, 0] };
  const m = centre(b), d = sub(c.eye, m);
  return { ...c, eye: add(m, [d[0], d[2], d[1]] as V3), up: [0, 0, 1] };
}

$<HTMLSelectElement>("dataset").addEventListener("change", (e) => chooseDataset((e.target as HTMLSelectElement).value));
$<HTMLInputElement>("shading").addEventListener("change", sendSettings);
$<HTMLInputElement>("tint").addEventListener("change", () => lastFrame && drawTint(lastFrame));
$<HTMLInputElement>("box").addEventListener("change", (e) => {
  viewer.showBox = (e.target as HTMLInputElement).checked;
  viewer.dirty = true;
});
tf.onChange = sendTf;
$<HTMLSelectElement>("preset").addEventListener("change", (e) => {
  tf.state.preset = (e.target as HTMLSelectElement).value;
  tf.draw();
  sendTf();
});
for (const id of ["window", "level"] as const) {
  $<HTMLInputElement>(id).addEventListener("input", (e) => {
    tf.state[id] = Math.max(0.01, Number((e.target as HTMLInputElement).value) / 100);
    tf.draw();
    sendTf();
  });
}
const SAVED = "rendasunder.transfer-functions";
const savedTfs = (): Record<string, TfState> => JSON.parse(localStorage.getItem(SAVED) ?? "{}");
function listSavedTfs(): void {
  $<HTMLSelectElement>("tf-saved").innerHTML = `<option value="">load…</option>` +
    Object.keys(savedTfs()).map((n) => `<option>${n.replace(/</g, "&lt;")}</option>`).join("");
}
$("tf-save").addEventListener("click", () => {
  const name = $<HTMLInputElement>("tf-name").value.trim();
  if (!name) return toast("give the transfer function a name");
  localStorage.setItem(SAVED, JSON.stringify({ ...savedTfs(), [name]: tf.state }));
  listSavedTfs();
});
$<HTMLSelectElement>("tf-saved").addEventListener("change", (e) => {
  const s = savedTfs()[(e.target as HTMLSelectElement).value];
  if (s) {
    tf.load(s);
    $<HTMLSelectElement>("preset").value = s.preset;
  }
});

// -- flight paths -----------------------------------------------------------------------------

async function listPaths(): Promise<void> {
  const all = await api.paths();
  const ul = $("paths");
  ul.innerHTML = "";
  for (const p of all) {
    const li = document.createElement("li");
    li.dataset.id = p.id;
    if (selectedPath?.id === p.id) li.className = "selected";
    const name = document.createElement("span");
    name.textContent = `${p.name} · ${p.duration.toFixed(1)} s${p.builtin ? " · built in" : ""}`;
    li.appendChild(name);
    li.addEventListener("click", () => selectPath(p));
    if (!p.builtin) {
      const rename = button("rename", async () => {
        const n = prompt("new name", p.name);
        if (n) await api.renamePath(p.id, n).catch((e) => toast(e.message));
        listPaths();
      });
      const del = button("delete", async () => {
        await api.deletePath(p.id).catch((e) => toast(e.message));
        if (selectedPath?.id === p.id) selectedPath = null;
        listPaths();
      });
      li.append(rename, del);
    }
    ul.appendChild(li);
  }
}

function button(label: string, onClick: () => void): HTMLButtonElement {
  const b = document.createElement("button");
  b.textContent = label;
  b.addEventListener("click", (e) => {
    e.stopPropagation();
    onClick();
  });
  return b;
}

function selectPath(p: api.PathSummary): void {
  selectedPath = p;
  for (const li of $("paths").children) li.classList.toggle("selected", (li as HTMLElement).dataset.id === p.id);
  for (const id of ["play", "seek", "render-video"]) $<HTMLButtonElement>(id).disabled = false;
  playbackState(false, 0, p.duration);
}

function playbackState(isPlaying: boolean, time = 0, durationS = selectedPath?.duration ?? 0): void {
  playing = isPlaying;
  $("play").textContent = isPlaying ? "❚❚" : "▶";
  $<HTMLInputElement>("seek").value = String(durationS ? Math.round((1000 * time) / durationS) : 0);
  $("play-state").textContent = selectedPath ? `${time.toFixed(1)} / ${durationS.toFixed(1)} s` : "";
}

$("play").addEventListener("click", () => {
  if (!selectedPath) return;
  if (playing) {
    connection.send({ case: "flightPath", value: { action: Action.PAUSE } });
  } else {
    serverDriven = true;
    const t = (Number($<HTMLInputElement>("seek").value) / 1000) * selectedPath.duration;
    connection.send({ case: "flightPath", value: { action: Action.PLAY, path: selectedPath.id,
      loop: $<HTMLInputElement>("loop").checked, timeS: t >= selectedPath.duration ? 0 : t } });
  }
});
$<HTMLInputElement>("seek").addEventListener("input", (e) => {
  if (!selectedPath) return;
  serverDriven = true;
  const t = (Number((e.target as HTMLInputElement).value) / 1000) * selectedPath.duration;
  if (!playing) connection.send({ case: "flightPath", value: { action: Action.PLAY, path: selectedPath.id, timeS: t } });
  connection.send({ case: "flightPath", value: { action: playing ? Action.SEEK : Action.PAUSE, timeS: t } });
});

$("record").addEventListener("click", async () => {
  if (!recording) {
    recording = true;
    recorder.begin(performance.now(), viewer.cam);
    $("record").textContent = "■ stop";
    $("rec-state").textContent = "recording…";
    return;
  }
  recording = false;
  const keyframes = recorder.end(performance.now(), viewer.cam);
  $("record").textContent = "● record";
  $("rec-state").textContent = "";
  const name = prompt(`save the ${keyframes[keyframes.length - 1].t.toFixed(1)} s flight as`, `flight ${new Date().toLocaleTimeString()}`);
  if (!name || !dataset) return;
  try {
    const saved = await api.savePath(name, dataset.id, keyframes);
    await listPaths();
    selectPath(saved);
  } catch (e) {
    toast((e as Error).message);
  }
});

// -- offline render ---------------------------------------------------------------------------

let jobId = "";
$("render-video").addEventListener("click", async () => {
  if (!selectedPath || !dataset) return;
  try {
    const j = await api.startJob({ path: selectedPath.id, dataset: dataset.id, width: 800, height: 600, fps: 30, tf: tf.json(),
      settings: { shading: $<HTMLInputElement>("shading").checked } });
    jobId = j.id;
    pollJob();
  } catch (e) {
    toast((e as Error).message);
  }
});
$("job-cancel").addEventListener("click", () => jobId && api.cancelJob(jobId));
async function pollJob(): Promise<void> {
  if (!jobId) return;
  const j = await api.job(jobId).catch(() => null);
  const bar = $<HTMLProgressElement>("job-progress"), cancel = $("job-cancel"), links = $("job-links");
  bar.hidden = cancel.hidden = !j || j.status === "done" || j.status === "failed" || j.status === "cancelled";
  if (!j) return;
  bar.value = j.progress;
  links.innerHTML = j.status === "done" ? `<a href="${j.mp4}">MP4</a> <a href="${j.zip}">ZIP</a>` :
    j.status === "running" || j.status === "queued" ? `${j.done}/${j.total}` : j.status + (j.error ? `: ${j.error}` : "");
  if (j.status === "running" || j.status === "queued") setTimeout(pollJob, 500);
}

// -- snapshot ---------------------------------------------------------------------------------

$("snapshot").addEventListener("click", async () => {
  if (!dataset) return;
  const c = viewer.cam;
  try {
    const blob = await api.snapshot(dataset.id, {
      camera: { eye: c.eye, center: c.center, up: c.up, fov: c.fov }, tf: tf.json(), format: "png",
      width: Number($<HTMLInputElement>("snap-w").value), height: Number($<HTMLInputElement>("snap-h").value),
      shading: $<HTMLInputElement>("shading").checked,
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

// -- help -------------------------------------------------------------------------------------

$("help-table").innerHTML = [
  ["F", "switch orbit / fly mode"],
  ["drag, right-drag, wheel", "orbit: rotate, pan, zoom"],
  ["W S / ↑ ↓", "fly forward / back"],
  ["A D", "fly: strafe left / right"],
  ["Q E", "fly: down / up"],
  ["← →", "fly: turn"],
  ["click, then mouse", "fly: look around (pointer lock; Esc releases)"],
  ["Shift", "four times faster"],
  ["double-click / right-click", "transfer function: add / remove a point"],
  ["?", "this help"],
  ...STANDARD_MAPPING.map((m) => [`gamepad ${m.label}`, m.motion]),
].map(([k, v]) => `<tr><td><kbd>${k}</kbd></td><td>${v}</td></tr>`).join("");

// -- start ------------------------------------------------------------------------------------

listSavedTfs();
chooseDataset(new URLSearchParams(location.search).get("dataset") ?? "")
  .then(listPaths)
  .catch((e) => toast(`cannot reach the gateway: ${e.message}`));
requestAnimationFrame(tick);

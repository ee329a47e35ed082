// The live session with the gateway: hello on every (re)connect, then the user's camera, the
// transfer function and the settings out; frames, errors and playback in, handed to the page.
// While a flight path plays, the gateway drives the camera and the user's camera follows it, until
// the user steers again. Shared live (share), it tells the page who watches; opened from a watch
// link (watch), the page says Watch instead of Hello and shows the driver's frames, its camera
// following them, and sends nothing but the camera, and that only if the driver lets watchers
// take over.
import type { MessageInitShape } from "@bufbuild/protobuf";
import type { DatasetInfo } from "./api";
import { Box, Cam, valid, volumeBox } from "./camera";
import { cameraFromProto, cameraToProto, TfJson, tfToProto } from "./codec";
import { Connection, State } from "./connection";
import { ErrorCode } from "./gen/rendasunder/v1/render_pb";
import type { FlightPathControlSchema, Frame, ServerMessage, SessionInfo, SessionSettingsSchema, ShareState } from "./gen/rendasunder/v1/session_pb";
import { type GradientJson, withGradient } from "./gradient-editor";
import { type LabelsJson, withLabels } from "./panel-labels";
import type { Viewer } from "./viewer";

export type Settings = MessageInitShape<typeof SessionSettingsSchema>;
export type PathControl = MessageInitShape<typeof FlightPathControlSchema>;

// What the session sends besides the camera, read when it is sent.
export interface Scene {
  tf(): TfJson & GradientJson & LabelsJson;
  settings(): Settings;
}

export interface SessionEvents {
  state(s: State): void;
  frame(f: Frame): void;
  restarted(): void; // a new session, after a reconnect
  playback(playing: boolean, timeS?: number, durationS?: number): void;
  error(message: string): void;
  share(s: ShareState): void; // sharing live: the token, the watchers, whether they may steer
  watching(info: SessionInfo): void; // a watch link's session: its dataset and camera
}

const FOLLOW_AFTER_MS = 500; // a watcher that steered follows the shared camera again after this

export class Session {
  dataset: DatasetInfo | null = null;
  box: Box | null = null; // the dataset's, in world units
  following = false; // the user's camera follows a flight path the gateway plays
  watchToken = ""; // opened from a watch link: the session watched
  mayTakeOver = false; // a watcher: the driver lets watchers steer
  beforeHello = () => {}; // the page puts a linked view on screen before its first hello
  private greeting = false; // in beforeHello
  onSent = () => {}; // the camera, transfer function or settings went out: the URL follows
  private sequence = 0n;
  private steeredAt = -Infinity; // a watcher's last camera sent
  private applying = false; // a played path's camera is being set: not the user's, not sent back
  private readonly connection: Connection;

  constructor(private readonly viewer: Viewer, private readonly scene: Scene, private readonly events: SessionEvents) {
    this.connection = new Connection(() => this.hello(), (m) => this.receive(m), events.state);
  }

  get state(): State {
    return this.connection.state;
  }

  // Listens to the view's camera and opens the WebSocket.
  start(): void {
    this.viewer.onChange = () => {
      if (!this.applying) this.steered();
    };
    this.viewer.onEnd = () => this.sendCamera(false);
    this.connection.open();
  }

  hello(): void {
    if (this.watchToken) return this.connection.send({ case: "watch", value: { token: this.watchToken } });
    if (!this.dataset) return;
    this.greeting = true; // the view's size goes in the hello: a viewport before it is refused
    try {
      this.beforeHello();
    } finally {
      this.greeting = false;
    }
    const { width, height } = this.viewer.resize();
    this.connection.send({ case: "hello", value: { dataset: this.dataset.id, width, height, camera: cameraToProto(this.viewer.cam) } });
    this.sendTf();
    this.sendSettings();
  }

  resized(): void {
    const { width, height } = this.viewer.resize();
    if (!this.watchToken && !this.greeting) this.connection.send({ case: "viewport", value: { width, height } });
  }

  // Watches the session shared by a watch link's token (before start()).
  watch(token: string): void {
    this.watchToken = token;
  }

  // Shares this session live (again: with another allowTakeover), or stops sharing it.
  share(on: boolean, allowTakeover: boolean): void {
    this.connection.send({ case: "share", value: { share: on, allowTakeover } });
  }

  // The user moved the camera (a drag, keys, the pad, mouse look): a played path lets go of it.
  steered(): void {
    if (this.following) {
      this.following = false;
      this.events.playback(false);
    }
    this.sendCamera(true);
  }

  // The user's camera came to rest: the gateway refines its picture.
  rested(): void {
    this.sendCamera(false);
  }

  sendTf(): void {
    if (this.watchToken) return;
    const tf = this.scene.tf();
    this.connection.send({ case: "transferFunction", value: { body: withLabels(withGradient(tfToProto(tf), tf), tf) } });
    this.onSent();
  }

  sendSettings(): void {
    if (this.watchToken) return;
    this.connection.send({ case: "settings", value: this.scene.settings() });
    this.onSent();
  }

  // Play, pause or seek a flight path; playing, the user's camera follows the path's frames.
  control(c: PathControl, follow: boolean): void {
    if (follow) this.following = true;
    this.connection.send({ case: "flightPath", value: c });
  }

  // A frame on screen: during playback, the camera it shows becomes the user's.
  shown(f: Frame, camera: Cam): void {
    if (this.watchToken && performance.now() - this.steeredAt > FOLLOW_AFTER_MS) {
      this.applying = true;
      this.viewer.cam = camera;
      this.applying = false;
    }
    if (!f.playback || !this.following) return;
    this.applying = true;
    this.viewer.cam = camera;
    this.applying = false;
    this.events.playback(f.playback.playing, f.playback.timeS, f.playback.durationS);
  }

  private sendCamera(moving: boolean): void {
    const cam = this.viewer.cam;
    if (this.applying || !valid(cam) || (this.watchToken && !this.mayTakeOver)) return;
    if (this.watchToken) this.steeredAt = performance.now();
    this.sequence += 1n;
    this.connection.send({
      case: "camera",
      value: { camera: cameraToProto(cam), moving, sequence: this.sequence, clientTimeMs: performance.now() },
    });
    this.onSent();
  }

  // A watch link's session: its volume and camera, as the driver has them.
  private watching(info: SessionInfo): void {
    const d = info.dataset;
    if (d) {
      this.box = volumeBox(d.dims, d.spacing);
      this.viewer.setVolume(this.box);
    }
    if (info.camera) this.viewer.cam = cameraFromProto(info.camera);
    this.events.watching(info);
  }

  private receive(m: ServerMessage): void {
    switch (m.body.case) {
      case "frame":
        // A watcher's frames answer the driver's cameras, timed by the driver's clock.
        if (this.watchToken && m.body.value.cameraSequence !== this.sequence) m.body.value.cameraSequence = 0n;
        return this.events.frame(m.body.value);
      case "error":
        // A watch link whose session has ended (or never was) does not come back by reconnecting.
        if (this.watchToken && m.body.value.code === ErrorCode.NOT_FOUND) this.connection.stop();
        return this.events.error(m.body.value.message);
      case "share":
        this.mayTakeOver = m.body.value.allowTakeover;
        return this.events.share(m.body.value);
      case "playback": {
        const p = m.body.value;
        return this.events.playback(p.playing, p.timeS, p.durationS);
      }
      case "sessionInfo":
        if (m.body.value.watching) this.watching(m.body.value);
        return this.events.restarted();
      case "pong":
      case undefined:
        return;
    }
  }
}

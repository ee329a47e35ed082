// The live session with the gateway: hello on every (re)connect, then the user's camera, the
// transfer function and the settings out; frames, errors and playback in, handed to the page.
// While a flight path plays, the gateway drives the camera and the user's camera follows it, until
// the user steers again.
import type { MessageInitShape } from "@bufbuild/protobuf";
import type { DatasetInfo } from "./api";
import { Box, Cam, valid } from "./camera";
import { cameraToProto, TfJson, tfToProto } from "./codec";
import { Connection, State } from "./connection";
import type { FlightPathControlSchema, Frame, ServerMessage, SessionSettingsSchema } from "./gen/rendasunder/v1/session_pb";
import type { Viewer } from "./viewer";

export type Settings = MessageInitShape<typeof SessionSettingsSchema>;
export type PathControl = MessageInitShape<typeof FlightPathControlSchema>;

// What the session sends besides the camera, read when it is sent.
export interface Scene {
  tf(): TfJson;
  settings(): Settings;
}

export interface SessionEvents {
  state(s: State): void;
  frame(f: Frame): void;
  restarted(): void; // a new session, after a reconnect
  playback(playing: boolean, timeS?: number, durationS?: number): void;
  error(message: string): void;
}

export class Session {
  dataset: DatasetInfo | null = null;
  box: Box | null = null; // the dataset's, in world units
  following = false; // the user's camera follows a flight path the gateway plays
  private sequence = 0n;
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
    if (!this.dataset) return;
    const { width, height } = this.viewer.resize();
    this.connection.send({ case: "hello", value: { dataset: this.dataset.id, width, height, camera: cameraToProto(this.viewer.cam) } });
    this.sendTf();
    this.sendSettings();
  }

  resized(): void {
    const { width, height } = this.viewer.resize();
    this.connection.send({ case: "viewport", value: { width, height } });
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
    this.connection.send({ case: "transferFunction", value: { body: tfToProto(this.scene.tf()) } });
  }

  sendSettings(): void {
    this.connection.send({ case: "settings", value: this.scene.settings() });
  }

  // Play, pause or seek a flight path; playing, the user's camera follows the path's frames.
  control(c: PathControl, follow: boolean): void {
    if (follow) this.following = true;
    this.connection.send({ case: "flightPath", value: c });
  }

  // A frame on screen: during playback, the camera it shows becomes the user's.
  shown(f: Frame, camera: Cam): void {
    if (!f.playback || !this.following) return;
    this.applying = true;
    this.viewer.cam = camera;
    this.applying = false;
    this.events.playback(f.playback.playing, f.playback.timeS, f.playback.durationS);
  }

  private sendCamera(moving: boolean): void {
    const cam = this.viewer.cam;
    if (this.applying || !valid(cam)) return;
    this.sequence += 1n;
    this.connection.send({
      case: "camera",
      value: { camera: cameraToProto(cam), moving, sequence: this.sequence, clientTimeMs: performance.now() },
    });
  }

  private receive(m: ServerMessage): void {
    switch (m.body.case) {
      case "frame":
        return this.events.frame(m.body.value);
      case "error":
        return this.events.error(m.body.value.message);
      case "playback": {
        const p = m.body.value;
        return this.events.playback(p.playing, p.timeS, p.durationS);
      }
      case "sessionInfo":
        return this.events.restarted();
      case "pong":
      case undefined:
        return;
    }
  }
}

// The animation loop: on each animation frame it flies the camera by the held keys and the pad,
// adds to a flight being recorded, draws the view when something on it changed, and takes the
// camera-to-photon sample of a newly drawn frame.
import { fly, halfDiagonal, isStill } from "./camera";
import type { Frames } from "./frames";
import type { Hud } from "./hud";
import type { Input } from "./input";
import type { PathsPanel } from "./panel-paths";
import type { Session } from "./session";
import type { Viewer } from "./viewer";

export interface LoopParts {
  viewer: Viewer;
  input: Input;
  session: Session;
  paths: PathsPanel;
  frames: Frames;
  hud: Hud;
}

export class Loop {
  private last = performance.now();
  private flying = false; // steered by keys, pad or mouse look: coming to rest sends a still camera

  constructor(private readonly parts: LoopParts) {}

  start(): void {
    requestAnimationFrame((now) => this.tick(now));
  }

  // The user steered the camera by keys, the pad or mouse look.
  steered(): void {
    this.flying = true;
    this.parts.session.steered();
  }

  private tick(now: number): void {
    const { viewer, input, session, paths, frames, hud } = this.parts;
    const dt = Math.min(0.1, (now - this.last) / 1000);
    this.last = now;
    const motion = input.motion();
    if (!isStill(motion) && session.box) {
      const speed = 0.5 * halfDiagonal(session.box) * input.speedFactor; // a quarter diagonal a second
      viewer.cam = fly(viewer.cam, motion, dt, speed);
      this.steered();
    } else if (this.flying) {
      this.flying = false;
      session.rested();
    }
    paths.record(now);
    // Draw only when something changed: on a software-rendered browser a full-screen redraw every
    // animation frame takes the CPU the frames need.
    const drawStart = performance.now();
    if (viewer.dirty) viewer.draw();
    frames.drawn(drawStart, performance.now());
    hud.draw(now);
    requestAnimationFrame((t) => this.tick(t));
  }
}

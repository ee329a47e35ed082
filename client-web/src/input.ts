// The keyboard, the mouse in fly mode (pointer lock) and the gamepad, through the named actions
// of actions.ts: a press runs the page's function for its action; held keys and the pad add up to
// the motion the loop flies the camera with.
import { heldMotion, isHeld, isPress, keyAction, keyName, PressAction } from "./actions";
import { fly, Motion, still } from "./camera";
import { byId } from "./dom";
import { firstPad, motionFromPad } from "./gamepad";
import type { Viewer } from "./viewer";

const LOOK = 0.05; // mouse look: turn-rate units per pixel, applied over 1/30 s

export class Input {
  flyMode = false;
  private readonly held = new Set<string>(); // keys down, by keyName

  constructor(private readonly viewer: Viewer, private readonly modeLabel: HTMLElement) {}

  // `press` gives each press action its function; `looked` hears of each mouse-look turn.
  wire(press: Record<PressAction, () => void>, looked: () => void): void {
    window.addEventListener("keydown", (e) => {
      const target = e.target as HTMLElement;
      if (target.tagName === "INPUT" && (target as HTMLInputElement).type !== "range") return;
      const action = keyAction(e.key);
      if (action && isPress(action)) press[action]();
      else this.held.add(keyName(e.key));
    });
    window.addEventListener("keyup", (e) => this.held.delete(keyName(e.key)));
    window.addEventListener("blur", () => this.held.clear());
    const canvas = this.viewer.renderer.domElement;
    byId("viewport").addEventListener("click", () => {
      if (this.flyMode && document.pointerLockElement !== canvas) canvas.requestPointerLock?.();
    });
    document.addEventListener("mousemove", (e) => {
      if (!this.flyMode || document.pointerLockElement !== canvas) return;
      const look = { ...still(), yaw: e.movementX * LOOK, pitch: -e.movementY * LOOK };
      this.viewer.cam = fly(this.viewer.cam, look, 1 / 30, 0);
      looked();
    });
  }

  setFlyMode(on: boolean): void {
    this.flyMode = on;
    this.viewer.orbit(!on);
    this.modeLabel.textContent = on ? "fly" : "orbit";
  }

  // The held keys' motion (in fly mode) plus the first pad's (in both modes), each in [-1, 1].
  motion(): Motion {
    const m = this.flyMode ? heldMotion(this.held) : still();
    const pad = firstPad();
    if (pad) {
      const p = motionFromPad(pad);
      for (const k of Object.keys(m) as (keyof Motion)[]) m[k] = Math.max(-1, Math.min(1, m[k] + p[k]));
    }
    return m;
  }

  // Shift: four times the speed.
  get speedFactor(): number {
    return isHeld(this.held, "faster") ? 4 : 1;
  }
}

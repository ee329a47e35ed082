// The Gamepad API mapped to the motion actions of actions.ts (the thesis' trade-show joystick and
// foot pedals). The mapping is data, shown to the user in the help overlay, for the "standard"
// layout:
//   left stick          strafe (x right, y up)
//   right stick         yaw and pitch
//   right/left trigger  forward/back (pedals on a flight stick arrive as these axes or buttons)
//   right/left shoulder roll clockwise/anticlockwise
import { MOTIONS, MotionAction } from "./actions";
import { Motion, still } from "./camera";

export interface Mapping {
  label: string;
  action: MotionAction;
  // An axis with the sign that drives the action (sticks: up is -1), or a button.
  source: { axis: number; sign: 1 | -1 } | { button: number };
}

export const STANDARD_MAPPING: Mapping[] = [
  { label: "left stick →", action: "right", source: { axis: 0, sign: 1 } },
  { label: "left stick ↑", action: "up", source: { axis: 1, sign: -1 } },
  { label: "right stick →", action: "turn-right", source: { axis: 2, sign: 1 } },
  { label: "right stick ↑", action: "nose-up", source: { axis: 3, sign: -1 } },
  { label: "right trigger (R2)", action: "forward", source: { button: 7 } },
  { label: "left trigger (L2)", action: "back", source: { button: 6 } },
  { label: "right shoulder (R1)", action: "roll-clockwise", source: { button: 5 } },
  { label: "left shoulder (L1)", action: "roll-anticlockwise", source: { button: 4 } },
];

// Values inside the dead zone are 0; outside it they are rescaled so motion starts from 0.
export function deadZone(v: number, zone: number): number {
  const a = Math.abs(v);
  if (!Number.isFinite(v) || a <= zone) return 0;
  return (Math.sign(v) * (Math.min(a, 1) - zone)) / (1 - zone);
}

export interface PadState {
  axes: readonly number[];
  buttons: readonly { value: number; pressed: boolean }[];
}

export function motionFromPad(pad: PadState, zone = 0.15, mapping = STANDARD_MAPPING): Motion {
  const m = still();
  for (const k of mapping) {
    let v = 0;
    if ("axis" in k.source) v = k.source.sign * deadZone(pad.axes[k.source.axis] ?? 0, zone);
    else {
      const b = pad.buttons[k.source.button];
      v = b ? deadZone(b.value || (b.pressed ? 1 : 0), zone) : 0;
    }
    const { axis, sign } = MOTIONS[k.action];
    m[axis] = Math.max(-1, Math.min(1, m[axis] + sign * v));
  }
  return m;
}

// The first connected pad, if any.
export function firstPad(): PadState | null {
  const pads = typeof navigator !== "undefined" && navigator.getGamepads ? navigator.getGamepads() : [];
  for (const p of pads) if (p && p.connected) return p;
  return null;
}

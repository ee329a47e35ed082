// Input as named actions, Neuroglancer's way: a key or a gamepad control maps to an action name,
// and the page gives each press action a function. Motion actions, held or deflected, add up to
// the Motion the camera flies with on each animation frame. Pure, so the bindings are unit-tested.
import { Motion, still } from "./camera";

// Done once per key press.
export type PressAction = "toggle-help" | "close-help" | "toggle-fly";
// Held (a key) or deflected (a stick, a trigger): one direction of one degree of freedom.
export type MotionAction =
  | "forward" | "back" | "right" | "left" | "up" | "down"
  | "turn-right" | "turn-left" | "nose-up" | "roll-clockwise" | "roll-anticlockwise";
// Held: four times the speed.
export type Action = PressAction | MotionAction | "faster";

export const MOTIONS: Readonly<Record<MotionAction, { axis: keyof Motion; sign: 1 | -1 }>> = {
  forward: { axis: "forward", sign: 1 },
  back: { axis: "forward", sign: -1 },
  right: { axis: "strafeX", sign: 1 },
  left: { axis: "strafeX", sign: -1 },
  up: { axis: "strafeY", sign: 1 },
  down: { axis: "strafeY", sign: -1 },
  "turn-right": { axis: "yaw", sign: 1 },
  "turn-left": { axis: "yaw", sign: -1 },
  "nose-up": { axis: "pitch", sign: 1 },
  "roll-clockwise": { axis: "roll", sign: 1 },
  "roll-anticlockwise": { axis: "roll", sign: -1 },
};

// What each action does, for the help overlay.
export const ACTION_HELP: Readonly<Record<Action, string>> = {
  "toggle-help": "this help",
  "close-help": "close this help",
  "toggle-fly": "switch orbit / fly mode",
  forward: "forward",
  back: "back",
  right: "strafe right",
  left: "strafe left",
  up: "up",
  down: "down",
  "turn-right": "turn right",
  "turn-left": "turn left",
  "nose-up": "nose up",
  "roll-clockwise": "roll clockwise",
  "roll-anticlockwise": "roll anticlockwise",
  faster: "four times faster",
};

// Keys by KeyboardEvent.key in lower case, so that Shift+W is still "w".
export const KEY_BINDINGS: Readonly<Record<string, Action>> = {
  "?": "toggle-help",
  escape: "close-help",
  f: "toggle-fly",
  w: "forward",
  arrowup: "forward",
  s: "back",
  arrowdown: "back",
  d: "right",
  a: "left",
  e: "up",
  q: "down",
  arrowright: "turn-right",
  arrowleft: "turn-left",
  shift: "faster",
};

// The name a key is held under and bound by.
export const keyName = (key: string): string => key.toLowerCase();

export const keyAction = (key: string): Action | undefined => KEY_BINDINGS[keyName(key)];

export const isPress = (a: Action): a is PressAction =>
  a === "toggle-help" || a === "close-help" || a === "toggle-fly";

export const isMotion = (a: Action): a is MotionAction => a in MOTIONS;

// The motion of the held keys (by keyName): each degree of freedom -1, 0 or 1, however many of
// its keys are down.
export function heldMotion(held: Iterable<string>): Motion {
  const actions = new Set<MotionAction>();
  for (const key of held) {
    const a = KEY_BINDINGS[key];
    if (a && isMotion(a)) actions.add(a);
  }
  const m = still();
  for (const a of actions) m[MOTIONS[a].axis] += MOTIONS[a].sign;
  return m;
}

export const isHeld = (held: Iterable<string>, action: Action): boolean =>
  [...held].some((key) => KEY_BINDINGS[key] === action);

// The help overlay (`?`): the key bindings and the gamepad's mapping, made from the same tables
// the input uses, and the gestures of the mouse and of touch.
import { ACTION_HELP, Action, isMotion, KEY_BINDINGS, PressAction } from "./actions";
import { byId, element } from "./dom";
import { STANDARD_MAPPING } from "./gamepad";

const KEY_LABELS: Record<string, string> = {
  arrowup: "↑", arrowdown: "↓", arrowleft: "←", arrowright: "→", escape: "Esc", shift: "Shift",
};

const MOUSE: [string, string][] = [
  ["drag, right-drag, wheel", "orbit: rotate, pan, zoom"],
  ["click, then mouse", "fly: look around (pointer lock; Esc releases)"],
  ["double-click / right-click", "transfer function: add / remove a point"],
  ["drag, on a curve's point or a clip box handle", "move the point / that face of the box"],
  ["Alt-drag, up / down", "clip plane: nearer / farther"],
];

// Touch, on a phone or tablet: the orbit controls' gestures, and the same handles as the mouse's.
const TOUCH: [string, string][] = [
  ["one finger, drag", "orbit: rotate"],
  ["two fingers, pinch / drag", "orbit: zoom / pan"],
  ["a finger on a curve's point or a clip box handle, drag", "move the point / that face of the box"],
];

// Rows of the help: what to press, and what it does.
export function helpRows(): [string, string][] {
  const keys = new Map<Action, string[]>();
  for (const [key, action] of Object.entries(KEY_BINDINGS)) {
    keys.set(action, [...(keys.get(action) ?? []), KEY_LABELS[key] ?? key.toUpperCase()]);
  }
  return [
    // Keys steer only in fly mode; the pad in both.
    ...[...keys].map(([action, names]): [string, string] =>
      [names.join(" / "), isMotion(action) ? `fly: ${ACTION_HELP[action]}` : ACTION_HELP[action]]),
    ...MOUSE,
    ...TOUCH,
    ...STANDARD_MAPPING.map((m): [string, string] => [`gamepad ${m.label}`, ACTION_HELP[m.action]]),
  ];
}

// Fills the table; returns the functions of the help's press actions.
export function wireHelp(): Pick<Record<PressAction, () => void>, "toggle-help" | "close-help"> {
  const help = byId("help");
  byId("help-table").replaceChildren(...helpRows().map(([keys, what]) => {
    const key = element("td");
    key.appendChild(element("kbd", keys));
    const row = element("tr");
    row.append(key, element("td", what));
    return row;
  }));
  return {
    "toggle-help": () => {
      help.hidden = !help.hidden;
    },
    "close-help": () => {
      help.hidden = true;
    },
  };
}

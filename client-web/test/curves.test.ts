// @vitest-environment happy-dom
// The curve editors' logic: a dragged point keeps its order and its range; the nearest point
// within reach; the gradient-opacity curve's JSON (nothing when off) and message; and a finger's
// pointer events drag a point as the mouse's do.
import { describe, expect, it } from "vitest";
import { create } from "@bufbuild/protobuf";
import { TransferFunctionSchema } from "../src/gen/rendasunder/v1/render_pb";
import { defaultGradient, GradientEditor, gradientJson, withGradient } from "../src/gradient-editor";
import { dragPoint, nearestPoint, TfEditor, type Point } from "../src/tfeditor";

describe("curve points", () => {
  const pts: Point[] = [[0, 0], [100, 0.5], [255, 1]];

  it("drag between their neighbours, within the axis and 0..1, leaving the curve given alone", () => {
    expect(dragPoint(pts, 1, [300, 2], 255)[1]).toEqual([255, 1]);
    expect(dragPoint(pts, 1, [-5, -1], 255)[1]).toEqual([0, 0]);
    expect(dragPoint(pts, 0, [50, 0.3], 255)[0]).toEqual([50, 0.3]); // the first stops at the second
    expect(dragPoint(pts, 0, [150, 0.3], 255)[0]).toEqual([100, 0.3]);
    expect(pts[1]).toEqual([100, 0.5]);
  });

  it("are taken by the nearest within reach, or none", () => {
    expect(nearestPoint([[10, 10], [20, 10]], 17, 11, 8)).toBe(1);
    expect(nearestPoint([[10, 10], [20, 10]], 40, 40, 8)).toBe(-1);
  });
});

describe("gradient opacity", () => {
  it("adds nothing to the transfer function when off, its points when on", () => {
    const points = defaultGradient(50);
    expect(points).toEqual([[0, 0], [10, 1], [50, 1]]);
    expect(gradientJson({ on: false, points })).toEqual({});
    expect(gradientJson({ on: true, points: [] })).toEqual({});
    expect(gradientJson({ on: true, points: [[-1, 2], [5, 0.5]] })).toEqual({ gradient_opacity: [[0, 1], [5, 0.5]] });
  });

  it("goes in the message as magnitude and factor, and an empty curve as none", () => {
    const p = withGradient(create(TransferFunctionSchema, {}), { gradient_opacity: [[0, 0], [12.5, 1]] });
    expect(p.gradientOpacity.map((g) => [g.magnitude, g.factor])).toEqual([[0, 0], [12.5, 1]]);
    expect(withGradient(p, {}).gradientOpacity).toEqual([]);
  });

  it("spans its histogram's range and starts from the default curve", () => {
    const e = new GradientEditor(document.createElement("canvas"));
    e.setHistogram({ bins: 4, range: [0, 80], counts: [9, 3, 1, 0], samples: 13 });
    expect(e.state.points).toEqual(defaultGradient(80));
  });
});

describe("touch on the transfer-function editor", () => {
  // A 300 x 120 canvas at the page's origin, drawn at its own size.
  function editor(): { e: TfEditor; canvas: HTMLCanvasElement } {
    const canvas = document.createElement("canvas");
    canvas.width = 300;
    canvas.height = 120;
    canvas.getBoundingClientRect = () => ({ left: 0, top: 0, width: 300, height: 120, right: 300, bottom: 120, x: 0, y: 0, toJSON: () => ({}) });
    document.body.appendChild(canvas);
    const e = new TfEditor(canvas);
    e.setData([], 255, {});
    e.state.opacity = [[0, 0], [127.5, 0.5], [255, 1]];
    e.wire();
    return { e, canvas };
  }
  const pointer = (type: string, x: number, y: number, pointerType = "touch") =>
    new PointerEvent(type, { clientX: x, clientY: y, pointerId: 7, pointerType, button: 0, bubbles: true });

  it("takes no page gestures, and a finger near a point drags it", () => {
    const { e, canvas } = editor();
    expect(canvas.style.touchAction).toBe("none");
    let changes = 0;
    e.onChange = () => changes++;
    canvas.dispatchEvent(pointer("pointerdown", 150 + 12, 60 + 6)); // within a finger's reach, not a mouse's
    canvas.dispatchEvent(pointer("pointermove", 90, 30));
    canvas.dispatchEvent(pointer("pointerup", 90, 30));
    expect(e.state.opacity[1][0]).toBeCloseTo(76.5, 6);
    expect(e.state.opacity[1][1]).toBeCloseTo(0.75, 6);
    expect(changes).toBe(1);
    canvas.dispatchEvent(pointer("pointermove", 10, 10)); // after the finger lifts: nothing
    expect(e.state.opacity[1][0]).toBeCloseTo(76.5, 6);
  });

  it("the mouse needs to be nearer than a finger", () => {
    const { e, canvas } = editor();
    canvas.dispatchEvent(pointer("pointerdown", 150 + 12, 60 + 6, "mouse"));
    canvas.dispatchEvent(pointer("pointermove", 90, 30, "mouse"));
    expect(e.state.opacity[1]).toEqual([127.5, 0.5]);
  });
});

import { describe, expect, it } from "vitest";
import { axisLabels, frame, isOrientation, standardView, toward, viewLabel, volumeBox } from "../src/camera";

const box = volumeBox([20, 24, 18], [0.9, 1.3, 1.1]);

describe("anatomical orientation", () => {
  it("takes three letters, one of each pair, and nothing else", () => {
    for (const good of ["RAS", "LPS", "LIP", "SAR"]) expect(isOrientation(good)).toBe(true);
    for (const bad of ["RRS", "RAX", "ras", "RA", "RASR", null, 3, undefined]) expect(isOrientation(bad)).toBe(false);
  });

  it("finds each anatomical direction on its axis, signed", () => {
    // "LIP": +x to the left, +y inferior, +z posterior
    expect(toward("LIP", "L")).toEqual([1, 0, 0]);
    expect(toward("LIP", "R")).toEqual([-1, 0, 0]);
    expect(toward("LIP", "S")).toEqual([0, -1, 0]);
    expect(toward("LIP", "A")).toEqual([0, 0, -1]);
    // without an orientation, the core's orbit axes: front +Z, up +Y, left +X
    expect(toward(null, "A")).toEqual([0, 0, 1]);
    expect(toward(null, "S")).toEqual([0, 1, 0]);
  });

  it("labels the gizmo's axis ends and the view buttons", () => {
    expect(axisLabels("RAS")).toEqual(["R", "L", "A", "P", "S", "I"]);
    expect(axisLabels("LIP")).toEqual(["L", "R", "I", "S", "P", "A"]);
    expect(axisLabels(null)).toEqual(["+X", "−X", "+Y", "−Y", "+Z", "−Z"]);
    expect(viewLabel("LIP", "anterior")).toBe("A");
    expect(viewLabel(null, "anterior")).toBe("+Z");
    expect(viewLabel(null, "right")).toBe("−X");
    expect(viewLabel(null, "inferior")).toBe("−Y");
  });

  it("looks at the face from the front, superior up, and down on the crown anterior up", () => {
    const front = standardView(box, "LIP", "anterior", 100, 30);
    const f = frame(front);
    expect(f.forward[2]).toBeCloseTo(1, 9); // anterior is -z, so the camera looks along +z
    expect(f.up[1]).toBeCloseTo(-1, 9); // superior is -y
    expect(front.eye[2] - front.center[2]).toBeCloseTo(-100, 9);
    const top = frame(standardView(box, "LIP", "superior", 100, 30));
    expect(top.forward[1]).toBeCloseTo(1, 9);
    expect(top.up[2]).toBeCloseTo(-1, 9);
    const left = standardView(box, "RAS", "left", 50, 30);
    expect(left.eye[0] - left.center[0]).toBeCloseTo(-50, 9);
    expect(left.up).toEqual([0, 0, 1]);
  });
});

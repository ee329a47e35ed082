// Links to a view with a gradient-opacity curve and a clip box: both round-trip through the
// fragment and through the gateway's JSON, and a hostile one is refused naming what is wrong
// (not as an unknown key: the keys are known).
import { describe, expect, it } from "vitest";
import { checkView, encodeFragment, MAX_POINTS, parseFragment, ViewState } from "../src/urlstate";

const VIEW: ViewState = {
  v: 1,
  dataset: "ct",
  camera: { eye: [300.123457, 420.5, -200.25], center: [122.02, 122.02, 80.25], up: [0, 0, 1], fov: 30 },
  tf: {
    preset: "bone", window: 0.8, level: 0.45, opacity: [[0, 0], [80.5, 0.125], [255, 1]],
    gradient_opacity: [[0, 0], [12.75, 1], [63.5, 0.5]],
  },
  shading: true,
  mode: "composite",
  clip: { normal: [0.6, 0, -0.8], depth: -0.25 },
  clip_box: { min: [10.5, 0, 20.25], max: [200, 150.125, 160] },
};

describe("links to a view with a gradient curve and a clip box", () => {
  it("round-trips them through the fragment", () => {
    const text = encodeFragment(VIEW);
    expect(text).toMatch(/&gradient_opacity=0,0;12\.75,1;63\.5,0\.5/);
    expect(text).toMatch(/&clip_box=10\.5,0,20\.25,200,150\.125,160/);
    expect(parseFragment(`#${text}`)).toEqual({ view: VIEW });
  });

  it("round-trips them through the gateway's JSON", () => {
    expect(checkView(JSON.parse(JSON.stringify(VIEW)))).toEqual(VIEW);
  });

  it("leaves them out when off", () => {
    const { gradient_opacity: _, ...tf } = VIEW.tf!;
    const plain: ViewState = { ...VIEW, tf };
    delete plain.clip_box;
    const text = encodeFragment(plain);
    expect(text).not.toMatch(/gradient|clip_box/);
    expect(parseFragment(text)).toEqual({ view: plain });
  });

  it("keeps a box of one point (min equal to max)", () => {
    const flat = { ...VIEW, clip_box: { min: [5, 5, 5], max: [5, 5, 5] } } as ViewState;
    expect(parseFragment(encodeFragment(flat))).toEqual({ view: flat });
  });

  const base = encodeFragment(VIEW);
  const withField = (key: string, value: string) => base.replace(new RegExp(`${key}=[^&]*`), `${key}=${value}`);
  const bad: [string, string, RegExp][] = [
    ["a negative magnitude", withField("gradient_opacity", "-1,0;5,1"), /gradient-opacity point/],
    ["a factor above 1", withField("gradient_opacity", "0,0;5,1.5"), /gradient-opacity point/],
    ["a negative factor", withField("gradient_opacity", "0,-0.1;5,1"), /gradient-opacity point/],
    ["magnitudes out of order", withField("gradient_opacity", "5,0;1,1"), /magnitudes decrease/],
    ["NaN in the gradient curve", withField("gradient_opacity", "0,NaN;5,1"), /gradient-opacity point/],
    ["Infinity in the gradient curve", withField("gradient_opacity", "Infinity,0"), /gradient-opacity point/],
    ["an empty gradient curve", withField("gradient_opacity", ""), /gradient-opacity point/],
    ["a gradient point of three numbers", withField("gradient_opacity", "0,0,1"), /gradient-opacity point/],
    ["a gradient curve without a transfer function", `dataset=ct&camera=1,2,3,0,0,0,0,0,1,30&gradient_opacity=0,1`, /preset/],
    ["a clip box inside out", withField("clip_box", "5,0,0,1,1,1"), /clip box/],
    ["a clip box of five numbers", withField("clip_box", "0,0,0,1,1"), /clip box/],
    ["NaN in the clip box", withField("clip_box", "0,0,NaN,1,1,1"), /clip box/],
    ["Infinity in the clip box", withField("clip_box", "0,0,0,1,1,Infinity"), /clip box/],
    ["beyond a 32-bit float in the clip box", withField("clip_box", "0,0,0,1,1,1e39"), /clip box/],
    ["a clip box twice", `${base}&clip_box=0,0,0,1,1,1`, /twice/],
  ];
  it.each(bad)("refuses %s", (_, hash, says) => {
    const f = parseFragment(hash);
    expect(f).toHaveProperty("error");
    const error = (f as { error: string }).error;
    expect(error).toMatch(says);
    expect(error.length).toBeLessThan(200);
  });

  it("checks them from the gateway as hostile too", () => {
    const tf = VIEW.tf!;
    const curve = (gradient_opacity: unknown) => checkView({ ...VIEW, tf: { ...tf, gradient_opacity } });
    expect(curve(Array.from({ length: MAX_POINTS + 1 }, (_, i) => [i, 0]))).toMatch(/gradient-opacity curve needs 1 to 4096/);
    expect(curve(Array.from({ length: MAX_POINTS }, (_, i) => [i, 0]))).toHaveProperty("tf.gradient_opacity.length", MAX_POINTS);
    expect(curve([])).toMatch(/gradient-opacity curve needs/);
    expect(curve("0,1")).toMatch(/gradient-opacity curve needs/);
    expect(curve([[0, "1"]])).toMatch(/gradient-opacity point/);
    expect(curve([[0, true]])).toMatch(/gradient-opacity point/);
    expect(curve([{ 0: 0, 1: 1, length: 2 }])).toMatch(/gradient-opacity point/);
    const box = (clip_box: unknown) => checkView({ ...VIEW, clip_box });
    expect(box({ min: [0, 0, 0], max: [1, 1, 1], extra: 1 })).toMatch(/clip box/);
    expect(box({ min: [0, 0, 0] })).toMatch(/clip box/);
    expect(box({ min: [0, 0, 0], max: [1, 1] })).toMatch(/clip box/);
    expect(box({ min: [0, 0, "0"], max: [1, 1, 1] })).toMatch(/clip box/);
    expect(box({ min: [0, 2, 0], max: [1, 1, 1] })).toMatch(/clip box/);
    expect(box([[0, 0, 0], [1, 1, 1]])).toMatch(/clip box/);
    expect(box(null)).toMatch(/clip box/);
  });
});

// Links to a view: the fragment round-trips a view exactly enough to render the same frame, and a
// hostile link (unknown keys, NaN, degenerate cameras, curves out of order, odd encodings) is
// refused with a message, never half applied.
import { describe, expect, it, vi } from "vitest";
import { watchingText } from "../src/hud";
import { checkView, encodeFragment, MAX_POINTS, parseFragment, throttle, ViewState } from "../src/urlstate";

const VIEW: ViewState = {
  v: 1,
  dataset: "ct",
  camera: { eye: [300.123457, 420.5, -200.25], center: [122.02, 122.02, 80.25], up: [0, 0, 1], fov: 30 },
  tf: { preset: "bone", window: 0.8, level: 0.45, opacity: [[0, 0], [80.5, 0.125], [255, 1]] },
  shading: true,
  mode: "mip",
  clip: { normal: [0.6, 0, -0.8], depth: -0.25 },
  layout: "1+3",
};

describe("links to a view", () => {
  it("round-trips a view through the fragment", () => {
    const f = parseFragment(`#${encodeFragment(VIEW)}`);
    expect(f).toEqual({ view: VIEW });
  });

  it("keeps a camera to nine significant digits", () => {
    const eye: [number, number, number] = [Math.PI * 100, -Math.E, 1 / 3];
    const f = parseFragment(encodeFragment({ ...VIEW, camera: { ...VIEW.camera, eye } })) as { view: ViewState };
    f.view.camera.eye.forEach((x, i) => expect(Math.abs(x - eye[i])).toBeLessThan(1e-8 * Math.abs(eye[i]) + 1e-12));
  });

  it("leaves the defaults out", () => {
    const plain: ViewState = { v: 1, dataset: "ct", camera: VIEW.camera, shading: false, mode: "composite" };
    const text = encodeFragment(plain);
    expect(text).not.toMatch(/shading|mode|clip|tf|layout/);
    expect(parseFragment(text)).toEqual({ view: plain });
  });

  it("reads stored views and watch links, and nothing with them", () => {
    expect(parseFragment("#view=AbCdEfGhIjKlMn_-")).toEqual({ stored: "AbCdEfGhIjKlMn_-" });
    expect(parseFragment("#watch=0123456789abcdefABCDEF_-")).toEqual({ watch: "0123456789abcdefABCDEF_-" });
    expect(parseFragment("")).toBeNull();
    expect(parseFragment("#")).toBeNull();
    for (const bad of ["#view=short", "#view=AbCdEfGhIjKlMn_-&dataset=ct", "#watch=a b", "#watch=../../x"]) {
      expect(parseFragment(bad)).toHaveProperty("error");
    }
  });

  const base = encodeFragment(VIEW);
  const withField = (key: string, value: string) => base.replace(new RegExp(`${key}=[^&]*`), `${key}=${value}`);
  const bad: [string, string][] = [
    ["an unknown key", `${base}&colour=red`],
    ["a key twice", `${base}&shading=1`],
    ["NaN in the camera", withField("camera", "NaN,0,0,1,1,1,0,0,1,30")],
    ["Infinity in the camera", withField("camera", "Infinity,0,0,1,1,1,0,0,1,30")],
    ["hex in the camera", withField("camera", "0x10,0,0,1,1,1,0,0,1,30")],
    ["too few numbers", withField("camera", "1,2,3")],
    ["eye at the centre", withField("camera", "1,1,1,1,1,1,0,0,1,30")],
    ["up along the view", withField("camera", "0,0,0,0,0,1,0,0,1,30")],
    ["fov of 190", withField("camera", "0,0,9,0,0,0,0,1,0,190")],
    ["a dataset path", withField("dataset", "..%2Fetc")],
    ["bad percent-encoding", withField("dataset", "%E0%A4%A")],
    ["a preset with markup", withField("tf", "%3Cimg%3E,1,0.5")],
    ["window of 0", withField("tf", "bone,0,0.5")],
    ["alpha above 1", withField("opacity", "0,0;1,2")],
    ["a curve out of order", withField("opacity", "5,0;1,1")],
    ["an empty point", withField("opacity", "0,0;;1,1")],
    ["a zero clip normal", withField("clip", "0,0,0,0")],
    ["clip depth beyond the volume", withField("clip", "0,0,1,3")],
    ["shading of 2", withField("shading", "2")],
    ["an unknown mode", withField("mode", "xray")],
    ["a layout with a slash", withField("layout", "a%2Fb")],
  ];
  it.each(bad)("refuses %s", (_, hash) => {
    const f = parseFragment(hash);
    expect(f).toHaveProperty("error");
    expect((f as { error: string }).error.length).toBeLessThan(200);
  });

  it("checks a view from the gateway as hostile too", () => {
    expect(checkView(JSON.parse(JSON.stringify(VIEW)))).toEqual(VIEW);
    expect(checkView({ ...VIEW, extra: 1 })).toMatch(/unknown key "extra"/);
    expect(checkView({ ...VIEW, v: 2 })).toMatch(/version/);
    expect(checkView({ ...VIEW, camera: { ...VIEW.camera, fov: "30" } })).toMatch(/camera/);
    expect(checkView({ ...VIEW, camera: { ...VIEW.camera, eye: [1e39, 0, 0] } })).toMatch(/camera/);
    expect(checkView({ ...VIEW, tf: { ...VIEW.tf, opacity: Array.from({ length: MAX_POINTS + 1 }, (_, i) => [i, 0]) } })).toMatch(/4096/);
    expect(checkView({ ...VIEW, tf: { ...VIEW.tf, __proto__: { x: 1 }, extra: 1 } })).toMatch(/unknown key/);
    expect(checkView([VIEW])).toMatch(/not an object/);
    expect(checkView(null)).toMatch(/not an object/);
  });

  it("keeps a long curve short enough only through the gateway", () => {
    const opacity = Array.from({ length: 400 }, (_, i) => [i * 0.5, (i % 8) / 8] as [number, number]);
    const long = encodeFragment({ ...VIEW, tf: { ...VIEW.tf!, opacity } });
    expect(long.length).toBeGreaterThan(1500);
    expect(parseFragment(long)).toHaveProperty("view.tf.opacity", opacity);
  });
});

describe("throttle", () => {
  it("runs at most once per interval, after the last call", () => {
    vi.useFakeTimers();
    const run = vi.fn();
    const t = throttle(run, 300);
    for (let i = 0; i < 10; i++) t();
    expect(run).not.toHaveBeenCalled();
    vi.advanceTimersByTime(300);
    expect(run).toHaveBeenCalledTimes(1);
    t();
    vi.advanceTimersByTime(300);
    expect(run).toHaveBeenCalledTimes(2);
    vi.useRealTimers();
  });
});

describe("the HUD's watchers", () => {
  it("counts the watchers on the rate line, and says nothing with none", () => {
    expect(watchingText(0)).toBe("");
    expect(watchingText(3)).toBe(" · 3 watching");
  });
});

// A label map's colours in a link (urlstate.ts, panel-labels.ts): they round-trip to the swatch's 8
// bits a channel, and a hostile link (bad ids, colours, opacities, a label twice, too many) is
// refused with a message, never half applied.
import { describe, expect, it } from "vitest";
import { checkView, encodeFragment, parseFragment, ViewState } from "../src/urlstate";

const VIEW: ViewState = {
  v: 1,
  dataset: "frog",
  camera: { eye: [300, 420.5, -200.25], center: [250, 235, 102], up: [0, 0, 1], fov: 30 },
  shading: true,
  mode: "composite",
  labels: { "0": [0, 0, 0, 0], "1": [1, 51 / 255, 0, 1], "29": [0.2, 0.4, 0.6, 0.25], "65535": [1, 1, 1, 0.5] },
};

const fragment = (labels: string) => `#dataset=frog&camera=300,420.5,-200.25,250,235,102,0,0,1,30&labels=${labels}`;
const error = (hash: string) => (parseFragment(hash) as { error: string }).error;

describe("a label map in a link", () => {
  it("round-trips, compactly", () => {
    const text = encodeFragment(VIEW);
    expect(text).toContain("labels=0,000000,0;1,ff3300,1;29,336699,0.25;65535,ffffff,0.5");
    expect(parseFragment(`#${text}`)).toEqual({ view: VIEW });
  });

  it("is absent unless edited, and may be a map of none", () => {
    const { labels: _, ...plain } = VIEW;
    expect(encodeFragment(plain)).not.toContain("labels");
    expect(parseFragment(fragment(""))).toEqual({ view: { ...plain, shading: false, labels: {} } });
  });

  it("refuses bad ids, colours and opacities, and a label twice", () => {
    for (const bad of ["1,ff0000", "1,ff0000,1,2", "07,ff0000,1", "-1,ff0000,1", "1.5,ff0000,1", "x,ff0000,1", "__proto__,ff0000,1",
      "1,red,1", "1,ff00001,1", "1,#ff0000,1", "1,ff0000,NaN", "1,ff0000,", "1,ff0000,1;", ";"]) {
      expect(error(fragment(bad)), bad).toBe("the link's labels are not ID,RRGGBB,OPACITY;...");
    }
    expect(error(fragment("65536,ff0000,1"))).toBe('the label id "65536" is not a number 0..65535');
    expect(error(fragment("1,ff0000,1.5"))).toBe("label 1 is not [r, g, b, a] in 0..1");
    expect(error(fragment("1,ff0000,-0.1"))).toBe("label 1 is not [r, g, b, a] in 0..1");
    expect(error(fragment("1,ff0000,1e999"))).toBe("label 1 is not [r, g, b, a] in 0..1");
    expect(error(fragment("3,ff0000,1;3,00ff00,1"))).toBe("the link says label 3 twice");
    const many = Array.from({ length: 4097 }, (_, i) => `${i},ffffff,1`).join(";");
    expect(error(fragment(many))).toBe("the labels are more than 4096");
  });

  it("refuses a stored view's bad labels (the gateway's JSON form)", () => {
    const view = (labels: unknown) => checkView(JSON.parse(JSON.stringify({ ...VIEW, labels })));
    expect(view(VIEW.labels)).toEqual(VIEW);
    expect(view([[1, 1, 0, 0, 1]])).toBe("the labels are not an object of id: [r, g, b, a]");
    expect(view("1,ff0000,1")).toBe("the labels are not an object of id: [r, g, b, a]");
    expect(view({ "1": [1, 0, 0] })).toBe("label 1 is not [r, g, b, a] in 0..1");
    expect(view({ "1": [1, 0, 0, "1"] })).toBe("label 1 is not [r, g, b, a] in 0..1");
    expect(view({ "1.0": [1, 0, 0, 1] })).toBe('the label id "1.0" is not a number 0..65535');
    expect(checkView(JSON.parse(`{"v":1,"dataset":"frog","camera":${JSON.stringify(VIEW.camera)},"shading":false,"mode":"composite","labels":{"__proto__":[1,1,1,1]}}`)))
      .toBe('the label id "__proto__" is not a number 0..65535');
  });
});

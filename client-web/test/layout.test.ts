// @vitest-environment happy-dom
// The layout switch: the body says the layout (layout.css places the views by it), the slices show
// only beside the 3D view, and the 3D view is told its area changed; a name from outside (a link)
// that is no layout changes nothing.
import { describe, expect, it } from "vitest";
import { option } from "../src/dom";
import { isLayout, Layout } from "../src/layout";

function made() {
  const select = document.createElement("select");
  select.append(...["3d", "1+3", "2x2"].map((v) => option(v)));
  const parts = { select, resized: () => (parts.resizes += 1), slices: { shown: true }, resizes: 0 };
  const layout = new Layout(parts);
  layout.wire();
  return { layout, parts, select };
}

describe("layout", () => {
  it("starts with the 3D view alone", () => {
    const { layout, parts } = made();
    expect(layout.name).toBe("3d");
    expect(document.body.dataset.layout).toBe("3d");
    expect(parts.slices.shown).toBe(false);
  });

  it("shows the slices in 1+3 and 2x2, and resizes the 3D view each time", () => {
    const { layout, parts, select } = made();
    const before = parts.resizes;
    layout.name = "1+3";
    expect([document.body.dataset.layout, select.value, parts.slices.shown]).toEqual(["1+3", "1+3", true]);
    layout.name = "2x2";
    expect(document.body.dataset.layout).toBe("2x2");
    expect(parts.resizes).toBe(before + 2);
  });

  it("follows the chooser and says so", () => {
    const { layout, select } = made();
    let changes = 0;
    layout.onChange = () => (changes += 1);
    select.value = "2x2";
    select.dispatchEvent(new Event("change"));
    expect([layout.name, changes]).toEqual(["2x2", 1]);
  });

  it("ignores a name that is no layout", () => {
    const { layout, parts } = made();
    layout.name = "1+3";
    const resizes = parts.resizes;
    for (const bad of ["", "4x4", "3D", "<b>", "1+3 "]) {
      expect(isLayout(bad)).toBe(false);
      layout.name = bad as never;
    }
    expect([layout.name, document.body.dataset.layout, parts.resizes]).toEqual(["1+3", "1+3", resizes]);
  });
});

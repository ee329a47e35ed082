"""Label maps in Chromium against the real gateway and cluster (issue 19, item 4): a dataset of kind
"labels" opens in the labels view (its ids listed, each with a swatch, a toggle and an opacity; no
curve editors), and a scalar dataset brings the curves back; hiding a label removes its colour
from the frame, showing it brings it back, a small opacity darkens it, hide all leaves the view
empty. The label map is a
synthetic one of three ids written into the test's data folder, and the frog of ../shared/data
when it is there. Screenshots go to build/test-output/client/labels_*.png."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from test_client import Page, browser, client_stack, playwright  # noqa: F401 (browser: a fixture)
from test_client_orientation import open_dataset
from test_slices import write_raw

FROG = Path("/work/shared/data/pyvista_frog_tissues_labels")
# The share of the 3D view's canvas (the gizmo's corner left out) that is lit, and that is of each
# pure colour: red, green or blue, the other two channels under a tenth of it (shading scales a
# colour; the preset's colours have no channel under a quarter of their largest); and how bright
# the red pixels are, on average (0..255).
COLOURS = """() => {
  const src = document.querySelector('#viewport canvas'), r = src.getBoundingClientRect();
  const s = src.width / r.width, c = document.createElement('canvas');
  c.width = src.width; c.height = src.height;
  const g = c.getContext('2d'); g.drawImage(src, 0, 0);
  const d = g.getImageData(0, 0, c.width, c.height).data, gizmo = 100 * s;
  const n = { lit: 0, red: 0, green: 0, blue: 0 }; let all = 0, redLevel = 0;
  for (let y = 0; y < c.height; y++) for (let x = 0; x < c.width; x++) {
    if (x > c.width - gizmo && y > c.height - gizmo) continue;
    all++;
    const i = 4 * (y * c.width + x), p = [d[i], d[i + 1], d[i + 2]], top = Math.max(...p);
    if (top <= 30) continue;
    n.lit++;
    const k = p.indexOf(top);
    if (!p.every((v, j) => j === k || v < 0.1 * top)) continue;
    n[['red', 'green', 'blue'][k]]++;
    if (k === 0) redLevel += top;
  }
  const level = n.red ? redLevel / n.red : 0;
  for (const key in n) n[key] /= all;
  return { ...n, redLevel: level };
}"""


def label_map(folder: Path) -> None:
    """Three labels side by side along x in a box of 0 (background): 1 a box, 2 a ball, 3 a
    cylinder along z."""
    dims = (72, 48, 40)
    z, y, x = np.meshgrid(*(np.arange(d) for d in dims[::-1]), indexing="ij")
    v = np.zeros(dims[::-1], np.uint8)
    v[(x >= 4) & (x < 22) & (y >= 10) & (y < 38) & (z >= 8) & (z < 32)] = 1
    v[(x - 36) ** 2 + (y - 24) ** 2 + (z - 20) ** 2 < 11 ** 2] = 2
    v[((x - 58) ** 2 + (y - 24) ** 2 < 8 ** 2) & (z >= 6) & (z < 34)] = 3
    write_raw(folder, v, (1.0, 1.0, 1.0), "uint8")
    meta = json.loads((folder / "meta.json").read_text())
    (folder / "meta.json").write_text(json.dumps({**meta, "kind": "labels", "labels": [0, 1, 2, 3]}))


def outermost_label() -> int:
    """The frog's label seen first most often from outside, along the axes (its skeleton, 13)."""
    meta = json.loads((FROG / "meta.json").read_text())
    x, y, z = meta["dims"]
    v = np.fromfile(FROG / meta["raw_file"], np.uint8).reshape(z, y, x)
    counts = np.zeros(256, np.int64)
    for axis in range(3):
        inside = v > 0
        first = np.take_along_axis(v, np.expand_dims(inside.argmax(axis=axis), axis), axis).squeeze(axis)
        counts += np.bincount(first[inside.any(axis=axis)], minlength=256)
    return int(counts.argmax())


@pytest.fixture(scope="module")
def stack(tmp_path_factory):
    work = tmp_path_factory.mktemp("labels")
    data = work / "data"
    label_map(data / "labels3")
    if FROG.exists():
        (data / "frog").symlink_to(FROG)
    yield from client_stack(work)


def listed(p: Page) -> list[int]:
    return [int(i) for i in p.page.eval_on_selector_all("#label-list li", "rows => rows.map(r => r.dataset.label)")]


def row(label: int, what: str) -> str:
    return f'#label-list li[data-label="{label}"] input[type={what}]'


def changed(p: Page, action) -> dict:
    """Does `action` (an edit that sends the transfer function), then until the refined frame of
    it is on screen; the colours then."""
    frames = p.frames()
    action()
    p.wait_frames(frames + 1)
    p.settle()
    return p.page.evaluate(COLOURS)


def test_a_label_map_opens_in_the_labels_view_and_hiding_a_label_removes_its_colour(stack, browser):
    _, gw = stack
    p = open_dataset(browser, gw, "labels3")
    assert p.page.get_attribute("#tf-panel", "class") == "labels-view"
    assert listed(p) == [0, 1, 2, 3]
    assert p.page.is_hidden("#tf") and p.page.is_hidden("#gradient") and p.page.is_hidden("#window")
    assert p.page.input_value("#preset") == "labels"
    assert p.page.is_checked("#shading"), "a label map is shaded by default"
    assert not p.page.is_checked(row(0, "checkbox")), "the background starts hidden"
    assert all(p.page.is_checked(row(i, "checkbox")) for i in (1, 2, 3))
    p.shot("labels_01_preset_colours")
    first = p.page.evaluate(COLOURS)
    assert first["lit"] > 0.05, first

    # Each label a pure colour of its own: each shows.
    for label, colour in ((1, "#ff0000"), (2, "#00ff00")):
        changed(p, lambda: p.page.fill(row(label, "color"), colour))
    shown = changed(p, lambda: p.page.fill(row(3, "color"), "#0000ff"))
    p.shot("labels_02_red_green_blue")
    assert min(shown["red"], shown["green"], shown["blue"]) > 0.01, shown

    # Hidden, a label's colour is gone from the frame; the others stay.
    hidden = changed(p, lambda: p.page.uncheck(row(1, "checkbox")))
    p.shot("labels_03_label_1_hidden")
    assert hidden["red"] < 0.02 * shown["red"], (shown, hidden)
    assert hidden["green"] > 0.8 * shown["green"] and hidden["blue"] > 0.8 * shown["blue"], (shown, hidden)
    # The page's link carries the edited map: a new page opened at it shows label 1 hidden too.
    p.page.wait_for_function("() => location.hash.includes('labels=')")
    linked = Page(browser, gw)
    linked.page.goto(p.page.url)
    linked.wait_frames(1)
    linked.page.uncheck("#box")
    linked.settle()
    assert not linked.page.is_checked(row(1, "checkbox"))
    again = linked.page.evaluate(COLOURS)
    assert again["red"] < 0.02 * shown["red"] and again["green"] > 0.8 * shown["green"], (shown, again)
    assert not linked.errors, linked.errors
    linked.page.close()
    back = changed(p, lambda: p.page.check(row(1, "checkbox")))
    assert back["red"] > 0.9 * shown["red"], (shown, back)

    # A small opacity (0.03 a voxel): a darker red over the black background.
    faint = changed(p, lambda: p.page.fill(row(1, "range"), "3"))
    p.shot("labels_04_label_1_faint")
    assert faint["redLevel"] < 0.7 * shown["redLevel"], (shown, faint)

    none = changed(p, lambda: p.page.click("#labels-hide-all"))
    p.shot("labels_05_hide_all")
    assert none["lit"] < 0.002, none
    assert not any(p.page.is_checked(row(i, "checkbox")) for i in (0, 1, 2, 3))
    changed(p, lambda: p.page.click("#labels-show-all"))
    assert all(p.page.is_checked(row(i, "checkbox")) for i in (0, 1, 2, 3))

    # A scalar dataset brings the curves back, without the labels preset.
    frames = p.frames()
    p.page.select_option("#dataset", "ct")
    p.wait_frames(frames + 1)
    p.settle()
    assert p.page.is_visible("#tf") and p.page.is_visible("#gradient") and p.page.is_hidden("#label-list")
    assert "labels" not in p.page.eval_on_selector_all("#preset option", "os => os.map(o => o.value)")
    assert not p.errors, p.errors


@pytest.mark.skipif(not FROG.exists(), reason="needs the frog in /work/shared/data")
def test_the_frog_lists_its_labels_and_hiding_its_outermost_label_shows_what_is_inside(stack, browser):
    _, gw = stack
    meta = json.loads((FROG / "meta.json").read_text())
    p = open_dataset(browser, gw, "frog")
    assert listed(p) == sorted(meta["labels"])
    p.shot("labels_06_frog")
    outer = outermost_label()
    red = changed(p, lambda: p.page.fill(row(outer, "color"), "#ff0000"))
    p.shot("labels_07_frog_outermost_red")
    assert red["red"] > 0.02, red
    inside = changed(p, lambda: p.page.uncheck(row(outer, "checkbox")))
    p.shot("labels_08_frog_outermost_hidden")
    assert inside["red"] < 0.02 * red["red"], (red, inside)
    assert inside["lit"] > 0.2 * red["lit"], f"without label {outer}, little of the frog shows: {inside}"
    assert not p.errors, p.errors

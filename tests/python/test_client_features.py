"""The gradient-opacity curve and the clip box (issue 19, items 2 and 3) in Chromium against the
real gateway and cluster (test_client.py's stack), and touch on the transfer-function editor:
turning gradient opacity on and moving its curve change the 3D picture; dragging a face of the
clip box cuts the volume, and beyond the kept box the picture is background; a finger's drag
moves a point of the opacity curve. Screenshots go to build/test-output/client/features_*.png."""
from __future__ import annotations

import time
from urllib.parse import unquote

import pytest

from browser_harness import browser_context
from test_client import SHOTS, Page, difference, playwright, stack  # noqa: F401  (stack: a fixture)

# The share of a region of the 3D view's canvas (CSS pixels, x from x0 to x1) brighter than the
# background: the frame's black, whatever the overlays add aside.
LIT = """([x0, x1]) => {
  const src = document.querySelector('#viewport canvas'), r = src.getBoundingClientRect();
  const s = src.width / r.width, c = document.createElement('canvas');
  c.width = src.width; c.height = src.height;
  const g = c.getContext('2d'); g.drawImage(src, 0, 0);
  const w = Math.max(1, Math.round((x1 - x0) * s)), d = g.getImageData(Math.round(x0 * s), 0, w, c.height).data;
  let n = 0; for (let i = 0; i < d.length; i += 4) if ((d[i] + d[i + 1] + d[i + 2]) / 3 > 30) n++;
  return n / (d.length / 4);
}"""


@pytest.fixture
def browser():
    with playwright.sync_playwright() as p, browser_context(p, viewport={"width": 1000, "height": 640}) as ctx:
        yield ctx


@pytest.fixture
def touch_browser():
    with playwright.sync_playwright() as p, browser_context(
            p, viewport={"width": 1000, "height": 640}, has_touch=True) as ctx:
        yield ctx


def new_picture(p: Page, frames: int) -> list[float]:
    p.wait_frames(frames + 1)
    p.settle()
    return p.thumbnail()


def test_the_gradient_opacity_curve_changes_the_picture(stack, browser):
    _, gw = stack
    p = Page(browser, gw)
    p.settle()
    assert p.page.locator("#gradient-tf").is_hidden(), "off, the curve is not shown"
    before, frames = p.thumbnail(), p.frames()
    p.page.check("#gradient")
    on = new_picture(p, frames)
    p.shot("features_01_gradient_opacity_on")
    # The bone preset shows surfaces already: the default curve (knee at a fifth) thins them.
    assert difference(before, on) > 0.3, "gradient opacity did not change the picture"
    # The curve's knee (the second point, at a fifth of the magnitudes, factor 1) dragged to the
    # right: only the sharper edges keep their opacity.
    box = p.page.locator("#gradient-tf").bounding_box()
    frames = p.frames()
    p.page.mouse.move(box["x"] + box["width"] * 0.2, box["y"] + 1)
    p.page.mouse.down()
    p.page.mouse.move(box["x"] + box["width"] * 0.7, box["y"] + 1, steps=6)
    p.page.mouse.up()
    moved = new_picture(p, frames)
    p.shot("features_02_gradient_curve_moved")
    assert difference(on, moved) > 1, "moving the gradient curve did not change the picture"
    assert difference(before, moved) > 1.5
    frames = p.frames()
    p.page.uncheck("#gradient")
    off = new_picture(p, frames)
    assert difference(before, off) < 1, "off, the picture is not the one without gradient opacity"
    assert not p.errors, p.errors


def test_dragging_a_face_of_the_clip_box_cuts_the_volume(stack, browser):
    _, gw = stack
    p = Page(browser, gw)
    p.settle()
    p.page.uncheck("#box")  # the volume's outline would be drawn where the cut leaves background
    before, frames = p.thumbnail(), p.frames()
    p.page.check("#clip-box")
    p.wait_frames(frames + 1)
    p.settle()
    p.shot("features_03_clip_box_on")
    assert difference(before, p.thumbnail()) < 1, "the whole volume's box should keep everything"
    handles = p.page.evaluate("document.querySelector('#clip-box').handles")
    assert len(handles) == 6, handles
    # The handle drawn furthest left (the panel is on the right), dragged most of the way
    # towards its opposite face's handle.
    grab = min(handles, key=lambda h: h["x"])
    other = next(h for h in handles if h["axis"] == grab["axis"] and h["side"] != grab["side"])
    to = (grab["x"] + 0.6 * (other["x"] - grab["x"]), grab["y"] + 0.6 * (other["y"] - grab["y"]))
    cam = p.camera()
    frames = p.frames()
    p.page.mouse.move(grab["x"], grab["y"])
    p.page.mouse.down()
    p.page.mouse.move(*to, steps=10)
    p.page.mouse.up()
    p.wait_frames(frames + 1)
    p.settle()
    p.shot("features_04_clip_box_face_dragged")
    assert p.camera() == cam, "a handle's drag must not orbit"
    kept = p.page.evaluate("document.querySelector('#clip-box').handles")
    moved = next(h for h in kept if h["axis"] == grab["axis"] and h["side"] == grab["side"])
    assert abs(moved["x"] - grab["x"]) > 0.3 * abs(other["x"] - grab["x"]), (grab, moved)
    cut = p.thumbnail()
    assert difference(before, cut) > 2, "the cut did not change the picture"
    # Left of the kept box's outline (its corners' furthest left, less a margin for the lines),
    # what the volume showed there is gone.
    left = p.page.evaluate("document.querySelector('#clip-box').outline")
    edge = min(c["x"] for c in left) - 4
    assert edge > 20, f"the kept box reaches the left edge of the view ({edge:.0f} px)"
    lit_cut = p.page.evaluate(LIT, [0, edge])
    frames = p.frames()
    p.page.click("#clip-box-reset")
    p.wait_frames(frames + 1)
    p.settle()
    lit_before = p.page.evaluate(LIT, [0, edge])
    p.shot("features_05_clip_box_reset")
    assert lit_before > 0.05, f"little of the volume was left of {edge:.0f} px ({lit_before:.3f})"
    assert lit_cut < 0.1 * lit_before, \
        f"left of the kept box {lit_cut:.3f} of the view is lit (before the cut: {lit_before:.3f})"
    assert difference(before, p.thumbnail()) < 1, "reset keeps the whole volume again"
    assert not p.errors, p.errors


def opacity_curve(p: Page) -> list[list[float]]:
    """The opacity curve, as the page's link has it (urlstate.ts: opacity=V,A;V,A...)."""
    fields = dict(f.split("=", 1) for f in p.page.evaluate("location.hash").lstrip("#").split("&") if "=" in f)
    return [[float(x) for x in point.split(",")] for point in unquote(fields["opacity"]).split(";")]


def test_a_finger_drags_a_point_of_the_opacity_curve(stack, touch_browser):
    _, gw = stack
    p = Page(touch_browser, gw)
    p.settle()
    p.page.wait_for_function("location.hash.includes('opacity=')")
    curve = opacity_curve(p)
    value_max = p.page.evaluate(
        "fetch('/api/v1/datasets/ct').then(r => r.json()).then(d => d.value_max)")
    i = len(curve) // 2
    box = p.page.locator("#tf").bounding_box()
    x = box["x"] + curve[i][0] / value_max * box["width"]
    y = box["y"] + (1 - curve[i][1]) * box["height"]
    hi = curve[i + 1][0]
    dx = 0.3 * (hi - curve[i][0]) / value_max * box["width"]  # to the right, short of the next point
    y_to = box["y"] + box["height"] * 0.25
    before, frames = p.thumbnail(), p.frames()
    cdp = p.page.context.new_cdp_session(p.page)
    touch = lambda kind, points: cdp.send("Input.dispatchTouchEvent", {"type": kind, "touchPoints": points})  # noqa: E731
    touch("touchStart", [{"x": x + 3, "y": y + 3}])  # a finger lands near the point, not on it
    for k in range(1, 9):
        touch("touchMove", [{"x": x + dx * k / 8, "y": y + (y_to - y) * k / 8}])
        time.sleep(0.02)
    touch("touchEnd", [])
    p.wait_frames(frames + 1)
    p.settle()
    p.shot("features_06_touch_dragged_tf_point")
    after = opacity_curve(p)
    assert len(after) == len(curve)
    assert after[i][0] == pytest.approx(curve[i][0] + dx / box["width"] * value_max, abs=0.02 * value_max), (curve, after)
    assert after[i][1] == pytest.approx(0.75, abs=0.03), (curve, after)
    assert [after[j] for j in range(len(after)) if j != i] == [curve[j] for j in range(len(curve)) if j != i]
    assert difference(before, p.thumbnail()) > 0.5, "the new curve did not change the picture"
    assert not p.errors, p.errors

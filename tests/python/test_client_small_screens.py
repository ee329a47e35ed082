"""The browser client on small screens and by touch: a phone (390x844) and a small window
(800x500), emulated with touch in real Chromium against the real gateway and cluster. The view
fills the screen and the session renders at its size, the side panel collapses to a button, the
HUD and toasts keep out of the view's middle, a pinch zooms and a finger orbits (real touches,
sent through CDP). Screenshots go to build/test-output/client/small_*.png."""
from __future__ import annotations

import base64
import math
import time

import pytest

from browser_harness import browser_context
from test_client import SHOTS, Page, difference, playwright, stack  # noqa: F401 (stack: a fixture)

DEVICES = {
    "phone": {"viewport": {"width": 390, "height": 844}, "device_scale_factor": 3},
    "small": {"viewport": {"width": 800, "height": 500}, "device_scale_factor": 2},
}

# The overlays, and the share of the view's area none of them covers (on a 2-pixel grid); those
# of the HUD, the indicator and the toasts that reach into the view's middle half.
OVERLAYS = """() => {
  const view = document.querySelector('#viewport').getBoundingClientRect();
  const shown = (e) => { const s = getComputedStyle(e); return s.display !== 'none' && s.visibility !== 'hidden'; };
  const rects = (sel) => [...document.querySelectorAll(sel)].filter(shown).map((e) => e.getBoundingClientRect());
  const all = rects('#panel, #panel-toggle, #hud, #status, #toasts > div');
  let n = 0, covered = 0;
  for (let y = view.top + 1; y < view.bottom; y += 2)
    for (let x = view.left + 1; x < view.right; x += 2) {
      n++;
      if (all.some((r) => x >= r.left && x < r.right && y >= r.top && y < r.bottom)) covered++;
    }
  const mid = { left: view.left + view.width / 4, right: view.right - view.width / 4,
                top: view.top + view.height / 4, bottom: view.bottom - view.height / 4 };
  const inMiddle = [...document.querySelectorAll('#hud, #status, #toasts > div')].filter(shown).filter((e) => {
    const r = e.getBoundingClientRect();
    return r.width > 0 && r.left < mid.right && r.right > mid.left && r.top < mid.bottom && r.bottom > mid.top;
  }).map((e) => e.id || e.textContent);
  return { visible: 1 - covered / n, inMiddle, toasts: document.querySelectorAll('#toasts > div').length };
}"""

# The screen (a screenshot, as base64 PNG) against the view's own canvas, both at CSS size: the
# share of pixels black on the screen where the canvas is bright (a hole in the view), outside the
# transfer-function editor (its colour bar starts black).
HOLES = """async (png) => {
  const shot = new Image();
  shot.src = 'data:image/png;base64,' + png;
  await shot.decode();
  const w = innerWidth, h = innerHeight;
  const grey = (src) => {
    const c = document.createElement('canvas'); c.width = w; c.height = h;
    const g = c.getContext('2d'); g.drawImage(src, 0, 0, w, h);
    const d = g.getImageData(0, 0, w, h).data, out = new Float32Array(w * h);
    for (let i = 0; i < out.length; i++) out[i] = (d[4 * i] + d[4 * i + 1] + d[4 * i + 2]) / 3;
    return out;
  };
  const screen = grey(shot), view = grey(document.querySelector('#viewport canvas'));
  const tf = document.querySelector('#tf').getBoundingClientRect();
  let holes = 0;
  for (let y = 0; y < h; y++)
    for (let x = 0; x < w; x++) {
      if (x >= tf.left && x < tf.right && y >= tf.top && y < tf.bottom) continue;
      if (screen[y * w + x] < 8 && view[y * w + x] > 60) holes++;
    }
  return holes / screen.length;
}"""

# What the view fills and what it is rendered at: the page's viewport, the canvas's drawing
# buffer (CSS size times the pixel ratio, capped at 2) and the last frame's size.
SIZES = """() => {
  const r = document.querySelector('#viewport').getBoundingClientRect(), c = document.querySelector('#viewport canvas');
  const ratio = Math.min(devicePixelRatio, 2);
  return { view: [r.left, r.top, r.width, r.height], page: [innerWidth, innerHeight],
           visual: [visualViewport.width, visualViewport.height, visualViewport.scale, scrollX, scrollY],
           buffer: [c.width, c.height], expected: [Math.round(r.width * ratio), Math.round(r.height * ratio)],
           frame: [window.rendasunder.last.width, window.rendasunder.last.height] };
}"""

# The canvas has the view's new size, and the last frame is a refined one of that size.
REFINED_AT_VIEW_SIZE = """() => {
  const c = document.querySelector('#viewport canvas'), l = window.rendasunder.last;
  return c.width === Math.round(innerWidth * Math.min(devicePixelRatio, 2))
    && l.width === c.width && l.height === c.height && l.refined;
}"""


@pytest.fixture(params=list(DEVICES))
def device(request):
    with playwright.sync_playwright() as p, browser_context(
            p, **DEVICES[request.param], is_mobile=True, has_touch=True) as ctx:
        yield request.param, ctx


class Touch:
    """Real touches through CDP (Input.dispatchTouchEvent), as a touch screen sends them."""

    def __init__(self, page):
        self.cdp = page.context.new_cdp_session(page)

    def send(self, kind, points):
        self.cdp.send("Input.dispatchTouchEvent", {
            "type": kind, "touchPoints": [{"x": x, "y": y, "id": i} for i, (x, y) in enumerate(points)]})

    def gesture(self, start, end, steps=12):
        """Fingers from `start` to `end` (lists of points), in straight lines."""
        self.send("touchStart", start)
        for s in range(1, steps + 1):
            f = s / steps
            self.send("touchMove", [(a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1])) for a, b in zip(start, end)])
            time.sleep(0.02)
        self.send("touchEnd", [])


def distance(camera) -> float:
    return math.dist(camera["eye"], camera["center"])


def open_page(ctx, gw) -> Page:
    """The page, its first frame given 15 s: a phone's is 780x1688 pixels, on a shared machine."""
    return Page(ctx, gw, first_frame_s=15)


def follows(p, before, timeout=20) -> float:
    """Waits until the picture differs from `before` (the frames of the new camera come), then for
    it to settle; its difference from `before`."""
    deadline = time.time() + timeout
    while difference(before, p.thumbnail()) <= 3 and time.time() < deadline:
        time.sleep(0.2)
    p.settle()
    return difference(before, p.thumbnail())


def panel_collapsed(p) -> bool:
    return p.page.get_attribute("#panel-toggle", "aria-expanded") == "false"


def toggle_panel(p, collapsed: bool) -> None:
    p.page.tap("#panel-toggle")
    visibility = "hidden" if collapsed else "visible"
    p.page.wait_for_function(f"getComputedStyle(document.querySelector('#panel')).visibility === '{visibility}'")
    time.sleep(0.4)  # the slide


def test_the_view_fills_the_screen_and_the_panel_collapses(stack, device):
    _, gw = stack
    name, ctx = device
    p = open_page(ctx, gw)
    p.settle()
    s = p.page.evaluate(SIZES)
    w, h = s["page"]
    assert s["view"] == [0, 0, w, h] and s["visual"] == [w, h, 1, 0, 0], s
    assert s["buffer"] == s["expected"] == s["frame"], s  # the session renders at the view's size
    assert panel_collapsed(p) == (w < 700)  # a narrow window starts with the panel collapsed
    if not panel_collapsed(p):
        toggle_panel(p, collapsed=True)
    o = p.page.evaluate(OVERLAYS)
    p.shot(f"small_{name}_1_collapsed")
    assert o["visible"] >= 0.9, o
    assert not o["inMiddle"], o

    toggle_panel(p, collapsed=False)
    p.settle()
    opened = p.page.evaluate(OVERLAYS)
    panel = p.page.locator("#panel").bounding_box()
    assert panel["x"] >= 0 and panel["x"] + panel["width"] <= w and panel["y"] + panel["height"] <= h, panel
    assert opened["visible"] < o["visible"] - 0.2, opened  # the panel is over the view
    # Rejected snapshots (too large) make a burst of toasts: the newest few, out of the middle.
    p.page.fill("#snap-w", "99999")
    for _ in range(5):
        with p.page.expect_response(lambda r: r.url.endswith("/snapshot")) as rejected:
            p.page.tap("#snapshot")
        assert 400 <= rejected.value.status < 500
    time.sleep(0.3)  # the last toast goes up
    toasted = p.page.evaluate(OVERLAYS)
    assert toasted["toasts"] == 3 and not toasted["inMiddle"], toasted
    p.shot(f"small_{name}_2_panel_open")
    # The panel made see-through: no part of the view is missing on the screen around or under it
    # (Chromium's compositor once cut a hole at the editor's mirror image).
    p.page.evaluate("document.querySelector('#panel').style.background = 'none'")
    time.sleep(0.3)
    shot = p.page.screenshot(path=str(SHOTS / f"small_{name}_2b_panel_see_through.png"))
    holes = p.page.evaluate(HOLES, base64.b64encode(shot).decode())
    assert holes < 0.002, f"{holes:.1%} of the view is a black hole on the screen"
    p.page.evaluate("document.querySelector('#panel').style.background = ''")

    toggle_panel(p, collapsed=True)
    p.page.wait_for_function("document.querySelectorAll('#toasts > div').length === 0", timeout=10000)
    closed = p.page.evaluate(OVERLAYS)
    assert closed["visible"] >= 0.9, closed
    p.shot(f"small_{name}_3_closed_again")

    # Turned on its side: the panel stays as the button left it, the view fills the new screen
    # and the frames come at its size.
    p.page.set_viewport_size({"width": h, "height": w})
    p.page.wait_for_function(REFINED_AT_VIEW_SIZE, timeout=20000)
    s = p.page.evaluate(SIZES)
    assert s["page"] == [h, w] and s["view"] == [0, 0, h, w], s
    assert s["buffer"] == s["expected"] == s["frame"], s
    assert panel_collapsed(p)
    p.shot(f"small_{name}_6_turned")
    assert not p.errors, p.errors


def test_a_pinch_zooms_and_a_finger_orbits(stack, device):
    _, gw = stack
    name, ctx = device
    p = open_page(ctx, gw)
    p.settle()
    if not panel_collapsed(p):
        toggle_panel(p, collapsed=True)
    w, h = p.page.evaluate("[innerWidth, innerHeight]")
    cx, cy = w / 2, h / 2
    touch = Touch(p.page)
    before, cam0 = p.thumbnail(), p.camera()

    # Fingers spread from 80 to 160 px apart: the camera comes to half its distance to the target.
    touch.gesture([(cx - 40, cy), (cx + 40, cy)], [(cx - 80, cy), (cx + 80, cy)])
    cam1 = p.camera()
    assert distance(cam1) / distance(cam0) == pytest.approx(0.5, abs=0.05), (distance(cam0), distance(cam1))
    assert follows(p, before) > 3, "the picture did not follow the pinch"
    p.shot(f"small_{name}_4_pinched")
    assert p.page.evaluate("[visualViewport.scale, scrollX, scrollY]") == [1, 0, 0]  # the page did not zoom

    # One finger across a third of the width: the camera turns about the target at its distance.
    zoomed = p.thumbnail()
    touch.gesture([(cx - w / 6, cy)], [(cx + w / 6, cy)])
    cam2 = p.camera()
    v1 = [e - c for e, c in zip(cam1["eye"], cam1["center"])]
    v2 = [e - c for e, c in zip(cam2["eye"], cam2["center"])]
    angle = math.degrees(math.acos(sum(a * b for a, b in zip(v1, v2)) / (math.hypot(*v1) * math.hypot(*v2))))
    assert angle > 20, f"the drag turned the camera {angle:.1f}°"
    assert distance(cam2) == pytest.approx(distance(cam1), rel=1e-3)
    assert follows(p, zoomed) > 3, "the picture did not follow the orbit"
    p.shot(f"small_{name}_5_orbited")

    # A pinch that starts on the HUD goes to the view too, and the page still does not zoom.
    hud = p.page.locator("#hud").bounding_box()
    hx, hy = hud["x"] + hud["width"] / 2, hud["y"] + hud["height"] / 2
    touch.gesture([(hx - 20, hy), (hx + 20, hy)], [(hx - 40, hy), (hx + 40, hy)])
    assert distance(p.camera()) / distance(cam2) == pytest.approx(0.5, abs=0.05)
    assert p.page.evaluate("[visualViewport.scale, scrollX, scrollY]") == [1, 0, 0]
    assert not p.errors, p.errors

"""The browser client end to end: Debian's Chromium, headless, driven by Playwright, against the
real gateway and cluster. Screenshots of every step go to build/test-output/client/."""
from __future__ import annotations

import math
import struct
import time
from pathlib import Path

import pytest

from browser_harness import DIST, available, browser_context
from gateway_harness import BUILD, Gateway
from test_cluster import Cluster

playwright = pytest.importorskip("playwright.sync_api", reason="pip playwright is in requirements.txt")
SHOTS = BUILD / "test-output" / "client"

if not available():
    pytest.skip("needs /usr/bin/chromium and a built client (make build)", allow_module_level=True)

# A small grey picture of the drawn canvas, to compare pictures without decoding screenshots.
THUMBNAIL = """() => {
  const src = document.querySelector('#viewport canvas');
  const c = document.createElement('canvas'); c.width = 64; c.height = 40;
  const g = c.getContext('2d'); g.drawImage(src, 0, 0, 64, 40);
  const d = g.getImageData(0, 0, 64, 40).data, out = [];
  for (let i = 0; i < d.length; i += 4) out.push((d[i] + d[i + 1] + d[i + 2]) / 3);
  return out;
}"""


def difference(a, b) -> float:
    return sum(abs(x - y) for x, y in zip(a, b)) / len(a)


def client_stack(work: Path):
    """A cluster of 2 workers over work/data (the CT head, and what the caller put there) and a
    gateway serving the built client: (cluster, gateway), stopped after."""
    cluster = Cluster(work, workers=2)
    gateway = Gateway(work, cluster.url, cluster.data, env={"RENDASUNDER_CLIENT": str(DIST)})
    SHOTS.mkdir(parents=True, exist_ok=True)
    try:
        yield cluster, gateway
    finally:
        gateway.stop()
        cluster.stop()


@pytest.fixture(scope="module")
def stack(tmp_path_factory):
    yield from client_stack(tmp_path_factory.mktemp("client"))


@pytest.fixture
def browser():
    with playwright.sync_playwright() as p, browser_context(
            p, viewport={"width": 1000, "height": 640}, accept_downloads=True) as ctx:
        yield ctx


class Page:
    def __init__(self, ctx, gw, init_script=None, first_frame_s=5):
        self.page = ctx.new_page()
        self.errors = []
        self.page.on("pageerror", lambda e: self.errors.append(str(e)))
        if init_script:
            self.page.add_init_script(init_script)
        self.t0 = time.time()
        self.page.goto(gw.url + "/")
        self.wait_frames(1, timeout=first_frame_s)  # the first frame within 5 s of page load, by default
        self.first_frame_s = time.time() - self.t0

    def frames(self) -> int:
        return self.page.evaluate("window.rendasunder.frames")

    def wait_frames(self, n, timeout=20):
        self.page.wait_for_function(f"window.rendasunder && window.rendasunder.frames >= {n}",
                                    timeout=timeout * 1000)

    def settle(self, timeout=20, quiet_s=0.4):
        """Until the last frame is a refined one and no other has come for quiet_s: a change sent
        as several messages (a drag on an editor) is answered by a refined frame for each, and the
        first of them is not the picture the drag ends on."""
        deadline = time.time() + timeout
        while True:
            self.page.wait_for_function("window.rendasunder.last && window.rendasunder.last.refined",
                                        timeout=max(1, deadline - time.time()) * 1000)
            n = self.frames()
            time.sleep(quiet_s)
            if self.frames() == n or time.time() > deadline:
                return

    def camera(self) -> dict:
        return self.page.evaluate("window.rendasunder.camera")

    def thumbnail(self):
        return self.page.evaluate(THUMBNAIL)

    def shot(self, name):
        self.page.screenshot(path=str(SHOTS / f"{name}.png"))


def test_first_frame_and_an_orbit_drag(stack, browser):
    _, gw = stack
    p = Page(browser, gw)
    assert p.first_frame_s < 5
    p.settle()
    p.shot("01_first_frame")
    before, cam0 = p.thumbnail(), p.camera()
    p.page.mouse.move(300, 320)
    p.page.mouse.down()
    for i in range(20):
        p.page.mouse.move(300 + 12 * i, 320 + 3 * i)
        time.sleep(0.02)
    p.page.mouse.up()
    p.settle()
    p.shot("02_after_drag")
    assert p.camera()["eye"] != cam0["eye"]
    assert difference(before, p.thumbnail()) > 3, "the drag did not change the picture"
    p.page.check("#tint")
    tinted = p.page.evaluate("""() => {
      const c = document.querySelector('#tint-layer'), d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
      let n = 0; for (let i = 3; i < d.length; i += 4) if (d[i]) n++; return n / (d.length / 4); }""")
    p.shot("02b_worker_tint")
    assert tinted > 0.05, "no brick footprints tinted"
    assert not p.errors, p.errors


def test_fly_keys_move_the_camera_into_the_volume(stack, browser):
    _, gw = stack
    p = Page(browser, gw)
    p.settle()
    p.page.keyboard.press("f")
    assert p.page.inner_text("#mode") == "fly"
    hi = [255 * 0.9570312, 255 * 0.9570312, 107 * 1.5]
    inside = lambda eye: all(0 <= e <= h for e, h in zip(eye, hi))
    assert not inside(p.camera()["eye"])
    # Held until the eye is inside (a loaded machine delivers the key's release late: a fixed
    # time could fly through and out the far side).
    p.page.keyboard.down("Shift")
    p.page.keyboard.down("w")
    deadline = time.time() + 10
    while not inside(p.camera()["eye"]) and time.time() < deadline:
        time.sleep(0.05)
    p.page.keyboard.up("w")
    p.page.keyboard.up("Shift")
    p.settle()
    p.shot("03_flown_in")
    eye = p.camera()["eye"]
    assert inside(eye), f"eye {eye} is not inside the volume"


def test_a_gamepad_moves_the_camera(stack, browser):
    _, gw = stack
    pad = """
      const pad = { id: 'test pad', index: 0, connected: true, mapping: 'standard', timestamp: 0,
        axes: [0, 0, 0.3, 0], buttons: Array.from({length: 17}, (_, i) => ({ value: i === 7 ? 1 : 0, pressed: i === 7, touched: false })) };
      navigator.getGamepads = () => [window.__padOn === false ? null : pad];
      window.addEventListener('load', () => window.dispatchEvent(new Event('gamepadconnected')));
    """
    p = Page(browser, gw, init_script=pad)
    cam0 = p.camera()
    time.sleep(1.0)
    p.page.evaluate("window.__padOn = false")
    p.settle()
    p.shot("04_gamepad")
    cam1 = p.camera()
    moved = math.dist(cam0["eye"], cam1["eye"])
    assert moved > 20, f"the pad moved the eye {moved:.1f} world units"
    turned = [c - e for c, e in zip(cam1["center"], cam1["eye"])]
    before = [c - e for c, e in zip(cam0["center"], cam0["eye"])]
    cos = sum(a * b for a, b in zip(turned, before)) / (math.hypot(*turned) * math.hypot(*before))
    assert cos < 0.99, "the right stick did not turn the camera"


def test_a_transfer_function_edit_changes_the_picture(stack, browser):
    _, gw = stack
    p = Page(browser, gw)
    p.settle()
    before = p.thumbnail()
    frames = p.frames()
    p.page.select_option("#preset", "hot")
    p.wait_frames(frames + 1)
    p.settle()
    after_preset = p.thumbnail()
    assert difference(before, after_preset) > 2
    # A point added to the opacity curve (double-click), near full opacity at 30% of the range.
    box = p.page.locator("#tf").bounding_box()
    frames = p.frames()
    p.page.mouse.dblclick(box["x"] + box["width"] * 0.3, box["y"] + box["height"] * 0.1)
    p.wait_frames(frames + 1)  # the last refined frame on screen is the old curve's until then
    p.settle()
    p.shot("05_transfer_function")
    assert difference(after_preset, p.thumbnail()) > 2


def test_record_save_reload_and_play_back(stack, browser):
    _, gw = stack
    p = Page(browser, gw)
    p.settle()
    p.page.on("dialog", lambda d: d.accept("e2e flight"))
    p.page.click("#record")
    p.page.mouse.move(300, 300)
    p.page.mouse.down()
    t_end = time.time() + 3
    x = 300
    while time.time() < t_end:
        x += 4
        p.page.mouse.move(x, 300)
        time.sleep(0.03)
    p.page.mouse.up()
    recorded_end = p.camera()
    p.page.click("#record")  # stop; the dialog names it
    p.page.wait_for_selector("#paths li:has-text('e2e flight')")
    p.page.reload()
    p.wait_frames(1, timeout=5)
    p.settle()
    p.page.click("#paths li:has-text('e2e flight') span")
    p.page.click("#play")
    seen = []
    deadline = time.time() + 20
    while time.time() < deadline:
        seen.append(p.camera()["eye"])
        if p.page.inner_text("#play") == "▶" and len(seen) > 5:
            break
        time.sleep(0.1)
    p.settle()
    p.shot("06_played_back")
    path = [pl for pl in gw.get("/api/v1/flightpaths").json()["flightpaths"] if pl["name"] == "e2e flight"][0]
    keys = gw.get(f"/api/v1/flightpaths/{path['id']}").json()["keyframes"]
    assert 2.5 < keys[-1]["t"] < 6  # 3 s of drag, then the click on stop
    distinct = {tuple(round(v, 1) for v in e) for e in seen}
    assert len(distinct) > 3, "the camera did not move during playback"
    end = p.camera()["eye"]
    assert math.dist(end, keys[-1]["camera"]["eye"]) < 1.0, (end, keys[-1]["camera"]["eye"])
    assert math.dist(end, recorded_end["eye"]) < 1.0


def test_a_snapshot_downloads_a_png_of_the_requested_size(stack, browser):
    _, gw = stack
    p = Page(browser, gw)
    p.settle()
    p.page.fill("#snap-w", "320")
    p.page.fill("#snap-h", "240")
    with p.page.expect_download() as d:
        p.page.click("#snapshot")
    data = Path(d.value.path()).read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    assert struct.unpack(">II", data[16:24]) == (320, 240)
    (SHOTS / "07_snapshot.png").write_bytes(data)


def test_a_gateway_restart_shows_reconnecting_then_frames(stack, browser):
    _, gw = stack
    p = Page(browser, gw)
    p.settle()
    gw.stop()
    p.page.wait_for_function("document.querySelector('#status').textContent.startsWith('reconnecting')", timeout=10000)
    p.shot("08_reconnecting")
    frames = p.frames()
    gw.start()
    p.wait_frames(frames + 1, timeout=30)
    p.page.wait_for_function("document.querySelector('#status').textContent === 'connected'")
    p.shot("09_reconnected")


def test_a_clip_plane_cuts_the_picture(stack, browser):
    _, gw = stack
    p = Page(browser, gw)
    p.settle()
    before = p.thumbnail()
    frames = p.frames()
    p.page.check("#clip")
    p.wait_frames(frames + 1)
    p.settle()
    p.shot("10_clip_plane")
    cut = p.thumbnail()
    assert difference(before, cut) > 2
    # Alt-drag upwards moves the plane towards the viewer: more is kept, the picture changes.
    p.page.keyboard.down("Alt")
    p.page.mouse.move(300, 400)
    p.page.mouse.down()
    p.page.mouse.move(300, 300, steps=5)
    p.page.mouse.up()
    p.page.keyboard.up("Alt")
    assert int(p.page.input_value("#clip-depth")) > 30
    p.settle()
    p.shot("11_clip_plane_moved")
    assert difference(cut, p.thumbnail()) > 1

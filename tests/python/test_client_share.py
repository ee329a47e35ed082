"""Sharing, in the browser client end to end (Debian's Chromium, headless, against the real
gateway and cluster): a link to a view opens the same frame in a fresh browser, and a watch link
shows the driver's frames live without slowing the driver. Screenshots go to
build/test-output/client/."""
from __future__ import annotations

import base64
import io
import time

import numpy as np
import pytest

from browser_harness import browser_context
from test_client import SHOTS, stack  # noqa: F401 (the fixture: a cluster and a gateway)

playwright = pytest.importorskip("playwright.sync_api")
from PIL import Image  # noqa: E402

VIEWPORT = {"width": 1000, "height": 640}

class Tab:
    def __init__(self, ctx, url):
        self.page = ctx.new_page()
        self.errors = []
        self.page.on("pageerror", lambda e: self.errors.append(str(e)))
        # Every frame's arrival at the browser's network layer, by its bytes (driver and watcher
        # get the same bytes for a frame), on the system's monotonic clock, in seconds.
        self.arrivals: dict[int, float] = {}
        self.cdp = ctx.new_cdp_session(self.page)
        self.cdp.on("Network.webSocketFrameReceived", self._arrived)
        self.cdp.send("Network.enable")
        self.page.goto(url)
        self.page.wait_for_function("window.rendasunder && window.rendasunder.frames >= 1", timeout=20_000)

    def _arrived(self, event) -> None:
        data = event["response"]["payloadData"]
        if event["response"]["opcode"] == 2 and len(data) > 2000:  # frames, not the small messages
            self.arrivals[hash(data)] = event["timestamp"]

    def frames(self) -> int:
        return self.page.evaluate("window.rendasunder.frames")

    def settle(self, quiet=1.0):
        """Until the last frame is refined and no more come for `quiet` seconds (the accumulated one)."""
        self.page.wait_for_function("window.rendasunder.last && window.rendasunder.last.refined", timeout=30_000)
        n = -1
        while n != self.frames():
            n = self.frames()
            time.sleep(quiet)

    def pixels(self) -> np.ndarray:
        url = self.page.evaluate("document.querySelector('#viewport canvas').toDataURL('image/png')")
        return np.asarray(Image.open(io.BytesIO(base64.b64decode(url.split(",", 1)[1]))).convert("RGB"), dtype=int)

    def drag(self, x0, y0, dx, dy, steps=20):
        m = self.page.mouse
        m.move(x0, y0)
        m.down()
        for i in range(1, steps + 1):
            m.move(x0 + dx * i / steps, y0 + dy * i / steps)
            time.sleep(0.02)
        m.up()

    def toasts(self) -> str:
        return self.page.inner_text("#toasts")

    def link(self) -> str:
        self.page.eval_on_selector("#share-link", "el => { el.value = '' }")
        self.page.click("#copy-link")
        self.page.wait_for_function("document.querySelector('#share-link').value !== ''")
        return self.page.input_value("#share-link")


def set_range(tab: Tab, selector: str, value: int) -> None:
    tab.page.eval_on_selector(selector, "(el, v) => { el.value = v; el.dispatchEvent(new Event('input')); }", value)


def a_view(tab: Tab, curve_points=1) -> None:
    """A camera (an orbit drag), a curve (points added) and a clip plane at a depth."""
    tab.settle()
    tab.drag(300, 320, 220, 60)
    box = tab.page.locator("#tf").bounding_box()
    for i in range(curve_points):
        x = 0.25 + 0.5 * i / max(1, curve_points)
        tab.page.mouse.dblclick(box["x"] + box["width"] * x, box["y"] + box["height"] * (0.1 + 0.3 * (i % 3)))
    tab.page.check("#clip")
    set_range(tab, "#clip-depth", -15)
    tab.settle()


def same_frame(a: Tab, b: Tab, name: str, lossless=False) -> None:
    pa, pb = a.pixels(), b.pixels()
    if pa.shape == pb.shape and np.abs(pa - pb).max() > 1:
        # The accumulated frame is the mean of several renders (planner.py): on a loaded machine it
        # may come more than a quiet second after the refined one. Both pages wait longer, once.
        a.settle(quiet=5.0)
        b.settle(quiet=5.0)
        pa, pb = a.pixels(), b.pixels()
    diff = np.abs(pa - pb)
    if diff.max() > 1:
        Image.fromarray(pa.astype(np.uint8)).save(SHOTS / f"{name}_expected.png")
        Image.fromarray(pb.astype(np.uint8)).save(SHOTS / f"{name}_actual.png")
        Image.fromarray(np.minimum(255, diff * 16).astype(np.uint8)).save(SHOTS / f"{name}_diff.png")
    assert pa.shape == pb.shape
    if lossless:  # PNG frames of two renders that agree to 1/255
        assert diff.max() <= 1, f"{np.mean(diff.max(axis=2) > 1):.3%} of pixels differ by more than 1/255"
        return
    # Within 1/255, but for JPEG's rounding: the refined frames are JPEG (quality 90) of two
    # renders that agree to 1/255 (the cluster's partitions may differ between them), and the
    # encoder turns that into up to a few levels in a few blocks (seen: 0.1% of pixels, at most 4).
    beyond = np.mean(diff.max(axis=2) > 1)
    assert beyond < 0.005, f"{beyond:.3%} of pixels differ by more than 1/255"
    assert diff.max() <= 8 and diff.mean() < 0.05, (diff.max(), diff.mean())


def test_a_link_opens_the_same_frame_in_a_fresh_browser(stack):  # noqa: F811
    _, gw = stack
    with playwright.sync_playwright() as p:
        with browser_context(p, viewport=VIEWPORT) as first:
            a = Tab(first, gw.url + "/")
            a.page.check("#lossless")  # still frames as PNG: the two pictures compare exactly
            a_view(a)
            link = a.link()
            assert "#dataset=ct&camera=" in link and "clip=" in link and "opacity=" in link, link
            assert "token" not in link
            # The page's own address follows the view too (throttled).
            a.page.wait_for_function("location.hash.includes('clip=')")
            a.page.screenshot(path=str(SHOTS / "share_01_view.png"))
            with browser_context(p, viewport=VIEWPORT) as second:
                b = Tab(second, link)
                b.page.check("#lossless")
                b.settle()
                b.page.screenshot(path=str(SHOTS / "share_02_link_opened.png"))
                cam_a, cam_b = a.page.evaluate("window.rendasunder.camera"), b.page.evaluate("window.rendasunder.camera")
                for k in ("eye", "center", "up"):
                    assert cam_b[k] == pytest.approx(cam_a[k], rel=1e-6, abs=1e-6)
                same_frame(a, b, "share_link", lossless=True)
                assert b.page.is_checked("#clip") and b.page.input_value("#clip-depth") == "-15"
                assert not a.errors and not b.errors, a.errors + b.errors


def fields(url: str) -> dict[str, str]:
    """A link's fragment, key by key (urlstate.ts)."""
    return dict(f.split("=", 1) for f in url.split("#", 1)[1].split("&"))


def gradient_and_box(tab: Tab) -> None:
    """Gradient opacity on, its curve's knee (the second point, at a fifth of the magnitudes)
    dragged right, and the clip box on, its leftmost face dragged 40% of the way in."""
    frames = tab.frames()
    tab.page.check("#gradient")
    tab.page.wait_for_function(f"window.rendasunder.frames > {frames}")
    tab.settle()
    box = tab.page.locator("#gradient-tf").bounding_box()
    m = tab.page.mouse
    m.move(box["x"] + box["width"] * 0.2, box["y"] + 1)
    m.down()
    m.move(box["x"] + box["width"] * 0.45, box["y"] + box["height"] * 0.3, steps=6)
    m.up()
    tab.page.check("#clip-box")
    handles = tab.page.evaluate("document.querySelector('#clip-box').handles")
    grab = min(handles, key=lambda h: h["x"])
    other = next(h for h in handles if h["axis"] == grab["axis"] and h["side"] != grab["side"])
    tab.drag(grab["x"], grab["y"], 0.4 * (other["x"] - grab["x"]), 0.4 * (other["y"] - grab["y"]), steps=10)
    tab.page.wait_for_function("location.hash.includes('clip_box=') && location.hash.includes('gradient_opacity=')")
    tab.settle()


def test_a_link_with_a_gradient_curve_and_a_clip_box_opens_the_same_frame(stack):  # noqa: F811
    _, gw = stack
    with playwright.sync_playwright() as p:
        with browser_context(p, viewport=VIEWPORT) as first:
            a = Tab(first, gw.url + "/")
            a.page.check("#lossless")
            a_view(a)
            gradient_and_box(a)
            link = a.link()
            sent = fields(link)
            assert "gradient_opacity" in sent and "clip_box" in sent, link
            a.page.screenshot(path=str(SHOTS / "share_04_gradient_and_box.png"))
            with browser_context(p, viewport=VIEWPORT) as second:
                b = Tab(second, link)
                b.page.check("#lossless")
                b.settle()
                b.page.screenshot(path=str(SHOTS / "share_05_gradient_and_box_opened.png"))
                assert not b.toasts(), b.toasts()
                assert b.page.is_checked("#gradient") and b.page.is_visible("#gradient-tf")
                assert b.page.is_checked("#clip-box")
                # The page's own link says the same curve and box (after the histogram came).
                b.page.wait_for_function("location.hash.includes('clip_box=')")
                mine = fields(b.page.evaluate("location.href"))
                assert (mine["gradient_opacity"], mine["clip_box"]) == (sent["gradient_opacity"], sent["clip_box"])
                same_frame(a, b, "share_gradient_and_box", lossless=True)
                # Each part counts: the link without it opens another picture.
                for key in ("gradient_opacity", "clip_box"):
                    c = Tab(second, link.replace(f"&{key}={sent[key]}", ""))
                    c.page.check("#lossless")
                    c.settle()
                    assert np.mean(np.abs(c.pixels() - a.pixels()).max(axis=2) > 1) > 0.01, f"{key} changes nothing"
                    c.page.close()
                assert not a.errors and not b.errors, a.errors + b.errors


def test_a_long_curve_goes_through_the_gateway(stack):  # noqa: F811
    _, gw = stack
    with playwright.sync_playwright() as p:
        with browser_context(p, viewport=VIEWPORT) as first:
            a = Tab(first, gw.url + "/")
            a.page.check("#lossless")
            a_view(a, curve_points=140)
            gradient_and_box(a)  # the gateway keeps them too (views.py)
            link = a.link()
            assert "#view=" in link and len(link) < 200, link
            with browser_context(p, viewport=VIEWPORT) as second:
                b = Tab(second, link)
                b.page.check("#lossless")
                b.settle()
                assert b.page.is_checked("#gradient") and b.page.is_checked("#clip-box") and not b.toasts()
                same_frame(a, b, "share_stored_link", lossless=True)


# A link that is valid as far as it goes: what is added to it decides.
VALID = "dataset=ct&camera=400,400,300,128,128,54,0,0,1,30&tf=bone,1,0.5&opacity=0,0;255,1"


def test_a_hostile_link_falls_back_to_the_default_view(stack):  # noqa: F811
    _, gw = stack
    with playwright.sync_playwright() as p, browser_context(p, viewport=VIEWPORT) as ctx:
        plain = Tab(ctx, gw.url + "/")
        plain.settle()
        default = plain.page.evaluate("window.rendasunder.camera")
        for hash_, says in (("#dataset=ct&camera=NaN,0,0,1,1,1,0,0,1,30", "camera"),
                            ("#dataset=ct&camera=1,2,3&evil=%3Cimg%20src=x%20onerror=alert(1)%3E", "unknown key"),
                            ("#view=AAAAAAAAAAAAAAAA", "cannot be had"),
                            (f"#{VALID}&gradient_opacity=5,0;1,1", "magnitudes decrease"),
                            (f"#{VALID}&gradient_opacity=-1,1", "gradient-opacity point"),
                            (f"#{VALID}&clip_box=5,0,0,1,1,1", "clip box"),
                            (f"#{VALID}&clip_box=0,0,0,1,1,Infinity", "clip box")):
            t = Tab(ctx, gw.url + "/" + hash_)
            t.page.wait_for_function("document.querySelector('#toasts').innerText.length > 0")
            assert says in t.toasts() and "default view" in t.toasts(), t.toasts()
            assert t.page.evaluate("window.rendasunder.camera") == default
            assert t.page.query_selector("#toasts img") is None
            t.page.close()


def test_a_watcher_follows_the_driver_and_a_stalled_one_does_not_slow_it(stack):  # noqa: F811
    _, gw = stack
    # Small windows: on a 2-core machine shared with the cluster, drawing a large frame in software
    # GL holds each page's main thread, where the arrivals are seen.
    small = {"width": 720, "height": 420}
    with playwright.sync_playwright() as p, \
            browser_context(p, viewport=small) as driving, browser_context(p, viewport=small) as watching:
        driver = Tab(driving, gw.url + "/")
        driver.settle()
        driver.page.click("#share-live")
        driver.page.wait_for_function("document.querySelector('#share-link').value.includes('#watch=')")
        watch_link = driver.page.input_value("#share-link")
        watcher = Tab(watching, watch_link)
        driver.page.wait_for_function("document.querySelector('#hud').innerText.includes('1 watching')")
        assert watcher.page.is_hidden("#panel") and "watching" in watcher.page.inner_text("#watching")
        # The driver moves; every frame it gets, the watcher gets within 200 ms.
        driver.arrivals.clear()
        watcher.arrivals.clear()
        driver.drag(100, 160, 200, 30, steps=60)
        driver.settle()
        watcher.settle()
        watcher.page.screenshot(path=str(SHOTS / "share_03_watcher.png"))
        sent, seen = driver.arrivals, watcher.arrivals
        assert len(sent) > 10
        followed = [1e3 * (seen[k] - t) for k, t in sent.items() if k in seen]
        assert len(followed) >= 0.9 * len(sent), f"the watcher saw {len(followed)} of {len(sent)} frames"
        # The gateway sends each frame to the watcher before the driver; what is measured here is
        # when each page's main thread took it (Chromium reports a WebSocket frame there), which
        # a loaded machine delays either way: the median says how far the watcher lags.
        lag = float(np.median(followed))
        assert lag < 200, f"the watcher's frames came a median {lag:.0f} ms after the driver's ({sorted(round(x) for x in followed)})"
        same_frame(driver, watcher, "share_watcher")
        # A watcher may not steer: its drag moves nothing at the driver.
        before = driver.frames()
        watcher.drag(100, 160, 200, 0)
        time.sleep(1)
        assert driver.frames() == before

        # The driver's frames over the same drag: with the watcher's page frozen (it reads
        # nothing: the gateway's queue for it drops frames) as many as with none.
        def drag_frames() -> int:
            n = driver.frames()
            driver.drag(300, 160, -200, -30, steps=80)
            got = driver.frames() - n
            driver.settle()
            return got

        watcher.page.close()
        driver.page.wait_for_function("!document.querySelector('#hud').innerText.includes('watching')")
        alone = drag_frames()
        stalled = Tab(watching, watch_link)
        driver.page.wait_for_function("document.querySelector('#hud').innerText.includes('1 watching')")
        cdp = watching.new_cdp_session(stalled.page)
        cdp.send("Page.setWebLifecycleState", {"state": "frozen"})
        watched = drag_frames()
        cdp.send("Page.setWebLifecycleState", {"state": "active"})
        stalled.page.close()
        driver.page.wait_for_function("!document.querySelector('#hud').innerText.includes('watching')")
        alone = min(alone, drag_frames())  # the machine's load drifts: the lesser of two, before and after
        assert watched >= 0.8 * alone, f"{watched} driver frames with a stalled watcher, {alone} without"
        assert not driver.errors, driver.errors

"""The slice views (issue 19, item 1) in Chromium against the real gateway and cluster
(test_client.py's stack): the 1+3 layout shows four pictures and the 3D view renders at its new,
smaller size; a click in the axial slice moves the crosshair in the other two (their planes and
crosshair lines change); the wheel pages; a drag carries the crosshair; 2x2, kept by the page's link; back to 3D only. Screenshots go to
build/test-output/client/slices_*.png."""
from __future__ import annotations

import time

import pytest

from browser_harness import browser_context
from test_client import SHOTS, Page, difference, playwright, stack  # noqa: F401  (stack: a fixture)

# A small grey picture of a view's canvas, and how much its pixels vary (0: one flat colour).
CANVAS = """(selector) => {
  const src = document.querySelector(selector);
  const c = document.createElement('canvas'); c.width = 48; c.height = 48;
  const g = c.getContext('2d'); g.drawImage(src, 0, 0, 48, 48);
  const d = g.getImageData(0, 0, 48, 48).data, out = [];
  for (let i = 0; i < d.length; i += 4) out.push((d[i] + d[i + 1] + d[i + 2]) / 3);
  return out;
}"""
VIEWS = {"z": "axial", "y": "coronal", "x": "sagittal"}


@pytest.fixture
def browser():
    with playwright.sync_playwright() as p, browser_context(p, viewport={"width": 1400, "height": 800}) as ctx:
        yield ctx


def view(axis: str) -> str:
    return f".slice-view[data-axis={axis}]"


def state(p: Page, axis: str) -> dict:
    return p.page.evaluate(f"(() => ({{ ...document.querySelector('{view(axis)}').dataset }}))()")


def picture(p: Page, selector: str) -> list[float]:
    return p.page.evaluate(CANVAS, selector)


def spread(values: list[float]) -> float:
    mean = sum(values) / len(values)
    return (sum((v - mean) ** 2 for v in values) / len(values)) ** 0.5


def wait_slices(p: Page, timeout=20) -> None:
    """Until every slice view shows the image of the plane it is on."""
    p.page.wait_for_function(
        "[...document.querySelectorAll('.slice-view')].every(v => v.dataset.shown !== undefined"
        " && v.dataset.shown === v.dataset.index)", timeout=timeout * 1000)
    time.sleep(0.3)  # drawn on the next animation frame


def settle_at_size(p: Page, timeout=20) -> int:
    """Until the last frame is the refined one at the 3D view's size; that width."""
    p.page.wait_for_function(
        "window.rendasunder.last && window.rendasunder.last.refined &&"
        " window.rendasunder.last.width === document.querySelector('#viewport canvas').width",
        timeout=timeout * 1000)
    time.sleep(0.3)
    return p.page.evaluate("window.rendasunder.last.width")


def test_slices_beside_the_3d_view_with_a_linked_crosshair(stack, browser):
    _, gw = stack
    p = Page(browser, gw)
    p.settle()
    full = p.page.evaluate("document.querySelector('#viewport canvas').width")
    assert not p.page.is_visible(view("z"))

    p.page.select_option("#layout", "1+3")
    wait_slices(p)
    width = settle_at_size(p)  # the 3D view renders at its new area, not the whole window's
    assert width < full * 0.6
    p.shot("slices_01_layout_1+3")
    # Four pictures: the 3D view and three slices, each far from a flat colour.
    for selector in ["#viewport canvas", *(f"{view(a)} canvas" for a in VIEWS)]:
        assert p.page.is_visible(selector), selector
        assert spread(picture(p, selector)) > 10, f"{selector} shows no picture"
    for axis, name in VIEWS.items():
        assert p.page.inner_text(f"{view(axis)} .slice-label").startswith(name)

    # A click in the axial slice moves the crosshair's x and y: the coronal (y) and sagittal (x)
    # views go to other planes and their crosshair lines move; the axial plane stays.
    before = {a: state(p, a) for a in VIEWS}
    pictures = {a: picture(p, f"{view(a)} canvas") for a in "xy"}
    box = p.page.locator(f"{view('z')} canvas").bounding_box()
    p.page.mouse.click(box["x"] + box["width"] * 0.3, box["y"] + box["height"] * 0.7)
    wait_slices(p)
    p.shot("slices_02_clicked_in_axial")
    after = {a: state(p, a) for a in VIEWS}
    assert after["z"]["index"] == before["z"]["index"]
    assert after["z"]["cross"] != before["z"]["cross"]
    for a in "xy":
        assert after[a]["index"] != before[a]["index"], (a, before[a], after[a])
        assert after[a]["cross"] != before[a]["cross"], (a, before[a], after[a])
        assert difference(pictures[a], picture(p, f"{view(a)} canvas")) > 1, f"{VIEWS[a]} did not change"
    # The click's column and row in the axial are the sagittal's and coronal's planes.
    x, y = (int(c) for c in after["z"]["cross"].split(","))
    assert (int(after["x"]["index"]), int(after["y"]["index"])) == (x, y)
    assert after["y"]["cross"].split(",")[0] == str(x)  # the coronal's vertical line: x

    # The wheel pages the axial plane; the others' horizontal line (z) follows.
    p.page.mouse.move(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)
    for _ in range(3):
        p.page.mouse.wheel(0, 100)
        time.sleep(0.05)
    wait_slices(p)
    paged = {a: state(p, a) for a in VIEWS}
    assert int(paged["z"]["index"]) == int(after["z"]["index"]) + 3
    assert paged["y"]["cross"].split(",")[1] == paged["z"]["index"]
    assert paged["x"]["cross"].split(",")[1] == paged["z"]["index"]

    # A drag up the coronal view (x across, z up) carries the axial plane with it.
    coronal = p.page.locator(f"{view('y')} canvas").bounding_box()
    cx = coronal["x"] + coronal["width"] / 2
    p.page.mouse.move(cx, coronal["y"] + coronal["height"] * 0.6)
    p.page.mouse.down()
    for i in range(1, 11):
        p.page.mouse.move(cx, coronal["y"] + coronal["height"] * (0.6 - 0.04 * i))
        time.sleep(0.03)
    p.page.mouse.up()
    wait_slices(p)
    dragged = {a: state(p, a) for a in VIEWS}
    assert int(dragged["z"]["index"]) > int(paged["z"]["index"])  # up the view is up z
    assert dragged["y"]["cross"].split(",")[1] == dragged["z"]["index"]
    assert dragged["y"]["index"] == paged["y"]["index"]

    p.page.select_option("#layout", "2x2")
    wait_slices(p)
    assert settle_at_size(p) < width
    p.shot("slices_03_layout_2x2")
    # The page's link (panel-share.ts's URL state) carries the layout: reloaded, it opens in 2x2.
    p.page.wait_for_function("location.hash.includes('layout=2x2')", timeout=10_000)
    p.page.reload()
    p.wait_frames(1)
    wait_slices(p)
    assert p.page.evaluate("document.body.dataset.layout") == "2x2"
    assert p.page.input_value("#layout") == "2x2"

    p.page.select_option("#layout", "3d")
    assert settle_at_size(p) == full
    assert not p.page.is_visible(view("z"))
    assert not p.errors, p.errors

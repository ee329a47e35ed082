"""The frame on screen, in Debian's Chromium at 1920x1080 device pixels: a frame of the canvas's
size is drawn texel for texel, a reduced one is upsampled by the client's Catmull-Rom shader in
the sRGB-encoded values the frame carries (client-web/src/frame-plane.ts). Real frames of the CT
head from the REST snapshot are put into the live session's WebSocket (Playwright routes it), so
they take the client's whole path: protobuf, decode, texture, shader. Each drawn canvas is
checked against a CPU reference of the same filter, and its footprint PSNR against the full
still frame must be no lower than the old bilinear stretch's."""
from __future__ import annotations

import base64
import logging
import re
import sys
import zlib
from pathlib import Path

import numpy as np
import pytest

from browser_harness import DIST, available, browser_context
from gateway_harness import ROOT, Gateway, rpb, spb
from reconstruction import bilinear_in_linear_light, catmull_rom
from test_cluster import Cluster

sys.path.insert(0, str(ROOT / "server"))
from gateway.session.planner import MOVING_QUALITY  # noqa: E402  the moving frames' JPEG quality

playwright = pytest.importorskip("playwright.sync_api", reason="pip playwright is in requirements.txt")
WIDTH, HEIGHT = 1920, 1080  # device pixels of the canvas
VIEW = {"azimuth": 30, "elevation": 20, "tf": "bone"}  # one orbit camera of the CT head
SHADER_TOLERANCE = 2  # max channel difference of the shader from its CPU reference
BACKGROUND_TOLERANCE = 4  # bench/motion.py's: JPEG noise on black is background
OUT = ROOT / "build" / "test-output" / "upsampling"
log = logging.getLogger(__name__)

if not available():
    pytest.skip("needs /usr/bin/chromium and a built client (make build)", allow_module_level=True)


# --- CPU references: reconstruction.py ------------------------------------------------------

def footprint(image: np.ndarray) -> np.ndarray:
    return image.max(axis=2) > BACKGROUND_TOLERANCE


def footprint_psnr(shown: np.ndarray, still: np.ndarray) -> float:
    """PSNR in dB over the pixels where either image is not background (bench/motion.py's)."""
    where = footprint(shown) | footprint(still)
    d = shown.astype(np.float64) - still
    mse = (d * d).sum(axis=2)[where].sum() / (3 * np.count_nonzero(where))
    return float(10 * np.log10(255.0 ** 2 / mse))


def write_png(path: Path, image: np.ndarray) -> None:
    """An h x w x 3 uint8 image as an 8-bit RGB PNG."""
    def chunk(kind: bytes, data: bytes) -> bytes:
        return len(data).to_bytes(4, "big") + kind + data + zlib.crc32(kind + data).to_bytes(4, "big")
    h, w, _ = image.shape
    rows = np.concatenate([np.zeros((h, 1), np.uint8), image.reshape(h, 3 * w)], axis=1)  # filter 0
    header = w.to_bytes(4, "big") + h.to_bytes(4, "big") + b"\x08\x02\0\0\0"  # 8-bit RGB
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header)
                     + chunk(b"IDAT", zlib.compress(rows.tobytes())) + chunk(b"IEND", b""))


# --- the page -----------------------------------------------------------------------------------

WAIT_TWO_DRAWS = "() => new Promise((r) => requestAnimationFrame(() => requestAnimationFrame(r)))"
# The pixels of an image source, as [width, height, base64 of the RGBA bytes].
_PIXELS = """(source) => {
  const canvas = new OffscreenCanvas(source.width, source.height), g = canvas.getContext('2d');
  g.drawImage(source, 0, 0);
  const d = g.getImageData(0, 0, canvas.width, canvas.height).data;
  let text = '';
  for (let i = 0; i < d.length; i += 0x8000) text += String.fromCharCode(...d.subarray(i, i + 0x8000));
  return [canvas.width, canvas.height, btoa(text)];
}"""
CANVAS = f"() => ({_PIXELS})(document.querySelector('#viewport canvas'))"
# The browser's own decoding of an image: what the client's texture holds.
DECODE = f"""async ([b64, type]) => {{
  const bytes = Uint8Array.from(atob(b64), (c) => c.charCodeAt(0));
  return ({_PIXELS})(await createImageBitmap(new Blob([bytes], {{ type }})));
}}"""
# The client's newest frame is the one of this size and length in bytes.
SHOWN = """([bytes, w, h]) => {
  const l = window.rendasunder.last;
  return l.bytes === bytes && l.width === w && l.height === h;
}"""


def rgb(pixels) -> np.ndarray:
    width, height, b64 = pixels
    return np.frombuffer(base64.b64decode(b64), np.uint8).reshape(height, width, 4)[..., :3]


class Screen:
    """The client in a page whose session socket the test can add frames to."""

    def __init__(self, ctx, gw, scale: int):
        self.scale, self.sequence, self.route = scale, 1 << 40, None
        self.page = ctx.new_page()
        self.errors: list[str] = []
        self.page.on("pageerror", lambda e: self.errors.append(str(e)))
        self.page.route_web_socket(re.compile(r"/ws"), self._connect)
        self.page.goto(gw.url + "/")
        # The session's own frames first. Any that come after a test frame are dropped: the
        # test's frames are numbered above the gateway's.
        self.page.wait_for_function("window.rendasunder?.last?.refined", timeout=60_000)
        self.page.uncheck("#box")

    def _connect(self, ws) -> None:
        ws.connect_to_server()
        self.route = ws

    def show(self, image: bytes, fmt: int, width: int, height: int) -> np.ndarray:
        """The canvas (device pixels) once the client has drawn `image` as its newest frame."""
        self.sequence += 1  # above the gateway's, so no frame of the session replaces it
        frame = spb.Frame(sequence=self.sequence, image=image, format=fmt, width=width, height=height)
        self.route.send(spb.ServerMessage(frame=frame).SerializeToString())
        self.page.wait_for_function(SHOWN, arg=[len(image), width, height], timeout=10_000)
        self.page.evaluate(WAIT_TWO_DRAWS)
        canvas = rgb(self.page.evaluate(CANVAS))
        assert canvas.shape == (HEIGHT, WIDTH, 3), f"the canvas is {canvas.shape[1]}x{canvas.shape[0]}"
        return canvas

    def decoded(self, image: bytes, mime: str) -> np.ndarray:
        return rgb(self.page.evaluate(DECODE, [base64.b64encode(image).decode(), mime]))

    def picture(self) -> np.ndarray:
        """Where the frame alone is on the canvas: all but the orientation gizmo's corner."""
        free = np.ones((HEIGHT, WIDTH), bool)
        corner = 100 * self.scale
        free[HEIGHT - corner:, WIDTH - corner:] = False
        return free


@pytest.fixture(scope="module")
def stack(tmp_path_factory):
    work = tmp_path_factory.mktemp("upsampling")
    cluster = Cluster(work, workers=2)
    gateway = Gateway(work, cluster.url, cluster.data, env={"RENDASUNDER_CLIENT": str(DIST)})
    yield gateway
    gateway.stop()
    cluster.stop()


@pytest.fixture(scope="module")
def frames(stack):
    """The CT head from one camera: the full-size still (PNG) and the same as a JPEG; 1/2 and
    1/4 of the size (by the divisor) as JPEGs of the moving session's quality."""
    def snapshot(width, height, fmt, quality=90):
        r = stack.get("/api/v1/datasets/ct/snapshot",
                      params={**VIEW, "width": width, "height": height, "format": fmt, "quality": quality})
        r.raise_for_status()
        return r.content
    return {
        "still": snapshot(WIDTH, HEIGHT, "png"),
        "full jpeg": snapshot(WIDTH, HEIGHT, "jpeg"),
        2: snapshot(WIDTH // 2, HEIGHT // 2, "jpeg", MOVING_QUALITY),
        4: snapshot(WIDTH // 4, HEIGHT // 4, "jpeg", MOVING_QUALITY),
    }


# The same 1920x1080 device pixels at a device pixel ratio of 1 and of 2.
@pytest.fixture(scope="module", params=[1, 2], ids=["dpr1", "dpr2"])
def screen(request, stack):
    scale = request.param
    with playwright.sync_playwright() as p, browser_context(
            p, device_scale_factor=scale, viewport={"width": WIDTH // scale, "height": HEIGHT // scale}) as ctx:
        s = Screen(ctx, stack, scale)
        yield s
        assert not s.errors, s.errors


def differs(shown: np.ndarray, expected: np.ndarray, free: np.ndarray, name: str,
            tolerance: int = 0) -> tuple[int, int]:
    """(the largest channel difference, the pixels that differ) where the frame alone is drawn;
    beyond `tolerance`, the actual, expected and difference images go to build/test-output."""
    d = np.abs(shown.astype(int) - expected).max(axis=2) * free
    worst, count = int(d.max()), int(np.count_nonzero(d))
    if worst > tolerance:
        OUT.mkdir(parents=True, exist_ok=True)
        write_png(OUT / f"{name}_actual.png", shown)
        write_png(OUT / f"{name}_expected.png", expected)
        grey = np.clip(d * 32, 0, 255).astype(np.uint8)
        write_png(OUT / f"{name}_diff.png", np.repeat(grey[..., None], 3, axis=2))
    return worst, count


def test_a_frame_of_the_canvas_size_is_drawn_texel_for_texel(screen, frames):
    free = screen.picture()
    still = screen.decoded(frames["still"], "image/png")
    assert np.count_nonzero(footprint(still)) > 0.05 * still.shape[0] * still.shape[1]
    shown = screen.show(frames["still"], rpb.IMAGE_FORMAT_PNG, WIDTH, HEIGHT)
    worst, count = differs(shown, still, free, f"exact_png_dpr{screen.scale}")
    assert not worst, f"the PNG still is drawn {worst} levels off at {count} pixels"
    decoded = screen.decoded(frames["full jpeg"], "image/jpeg")
    shown = screen.show(frames["full jpeg"], rpb.IMAGE_FORMAT_JPEG, WIDTH, HEIGHT)
    worst, count = differs(shown, decoded, free, f"exact_jpeg_dpr{screen.scale}")
    assert not worst, f"the JPEG frame is drawn {worst} levels off its decoded pixels at {count}"


@pytest.mark.parametrize("divisor", [2, 4])
def test_a_reduced_frame_is_upsampled_by_catmull_rom(screen, frames, divisor):
    free, still = screen.picture(), screen.decoded(frames["still"], "image/png")
    width, height = WIDTH // divisor, HEIGHT // divisor
    decoded = screen.decoded(frames[divisor], "image/jpeg")
    assert decoded.shape == (height, width, 3)
    shown = screen.show(frames[divisor], rpb.IMAGE_FORMAT_JPEG, width, height)
    worst, _ = differs(shown, catmull_rom(decoded, WIDTH, HEIGHT), free,
                       f"upsampled_1-{divisor}_dpr{screen.scale}", SHADER_TOLERANCE)
    assert worst <= SHADER_TOLERANCE, f"the shader is {worst} levels from its CPU reference"
    # On the real frame, it is at least as close to the full still as the old bilinear stretch,
    # both scored where the frame alone is drawn.
    ours = footprint_psnr(shown[free][None], still[free][None])
    old = footprint_psnr(bilinear_in_linear_light(decoded, WIDTH, HEIGHT)[free][None], still[free][None])
    log.info("1/%d: footprint PSNR %.2f dB drawn, %.2f dB bilinear", divisor, ours, old)
    assert ours >= old, f"Catmull-Rom {ours:.2f} dB, bilinear {old:.2f} dB"

"""The browser client's figures (issue 6), in Debian's Chromium (headless, software WebGL):
frames drawn per second and input-to-photon latency while dragging the camera, at 800x600 and
1920x1080 on the largest real dataset, and the client's own time per frame (JPEG decode and
texture upload, then the WebGL draw).

The page is the built client (client-web/dist) served by the gateway in front of
`rendasunder-cluster --workers 2 --threads 1`. Playwright drags the mouse across the view at 60
moves a second for --seconds. The page records each frame it puts on screen (window.rendasunder
.samples): the time from sending the camera to the end of the draw call that showed its frame,
the decode time and the draw time.
"""
import argparse
import math
import statistics
import sys
import tempfile
import time
from pathlib import Path

from playwright.sync_api import sync_playwright

from common import OUT, ROOT, command_text, largest_real_dataset, local_cluster, percentile, write_csv

sys.path.insert(0, str(ROOT / "tests" / "python"))
from gateway_harness import Gateway  # noqa: E402

ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking",
        "--disable-component-update", "--disable-sync", "--no-first-run"]


def drag(page, width, height, seconds):
    page.mouse.move(width * 0.3, height * 0.5)
    page.mouse.down()
    t0, i = time.time(), 0
    while time.time() - t0 < seconds:
        i += 1
        x = width * (0.3 + 0.2 * math.sin(i / 40))
        page.mouse.move(x, height * 0.5 + 20 * math.cos(i / 55))
        time.sleep(1 / 60)
    page.mouse.up()


def open_client(pw, gw, dataset, width, height):
    """The real client in a fresh headless Chromium at width x height, its first frame drawn and
    its samples cleared: (context, page)."""
    ctx = pw.chromium.launch_persistent_context(
        tempfile.mkdtemp(prefix="rendasunder-chromium-"), executable_path="/usr/bin/chromium",
        headless=True, args=ARGS, viewport={"width": width, "height": height}, device_scale_factor=1)
    page = ctx.new_page()
    page.goto(f"{gw.url}/?dataset={dataset}")
    page.wait_for_function("window.rendasunder && window.rendasunder.frames > 0", timeout=30000)
    time.sleep(1)
    page.evaluate("window.rendasunder.samples.length = 0")
    return ctx, page


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seconds", type=float, default=10)
    p.add_argument("--sizes", default="800x600,1920x1080")
    a = p.parse_args()
    meta = largest_real_dataset()
    dataset = meta.parent.name
    rows = []
    with local_cluster(meta) as (work, data, coordinator):
        gw = Gateway(work, coordinator, data, dataset=dataset,
                     env={"RENDASUNDER_CLIENT": str(ROOT / "client-web" / "dist")})
        try:
            with sync_playwright() as pw:
                for size in a.sizes.split(","):
                    w, h = map(int, size.split("x"))
                    ctx, page = open_client(pw, gw, dataset, w, h)
                    t0 = time.time()
                    drag(page, w, h, a.seconds)
                    elapsed = time.time() - t0
                    s = page.evaluate("window.rendasunder.samples")
                    ctx.close()
                    lat = [x["latencyMs"] for x in s]
                    client = [x["decodeMs"] + x["drawMs"] for x in s]
                    row = {"size": size, "frames": len(s), "fps": len(s) / elapsed,
                           "latency_p50_ms": percentile(lat, 50), "latency_p95_ms": percentile(lat, 95),
                           "decode_p50_ms": percentile([x["decodeMs"] for x in s], 50),
                           "draw_p50_ms": percentile([x["drawMs"] for x in s], 50),
                           "client_p50_ms": percentile(client, 50), "client_p95_ms": percentile(client, 95),
                           "kbytes_per_frame": statistics.mean(x["bytes"] for x in s) / 1e3 if s else 0}
                    rows.append(row)
                    print(f"{size}: {row['fps']:.1f} frames drawn/s; input-to-photon p50 {row['latency_p50_ms']:.0f} "
                          f"p95 {row['latency_p95_ms']:.0f} ms; client per frame p50 {row['client_p50_ms']:.1f} ms "
                          f"(decode {row['decode_p50_ms']:.1f}, draw {row['draw_p50_ms']:.1f}), p95 "
                          f"{row['client_p95_ms']:.1f} ms; {row['kbytes_per_frame']:.0f} kB/frame", flush=True)
        finally:
            gw.stop()
    write_csv(OUT / "client.csv", rows, list(rows[0]))
    print(f"dataset {dataset}; CSV {(OUT / 'client.csv').relative_to(ROOT)}")
    print("reproduce: " + command_text([sys.executable, str(Path(__file__)), *sys.argv[1:]]))


if __name__ == "__main__":
    main()

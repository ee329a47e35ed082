"""What the user sees while flying (issue 18): per dataset and viewport, a live session drags an
orbit at 60 camera updates a second, and its frames are judged against the still frames of the
same cameras.

The service is `make run`'s shape on loopback, one per dataset: `rendasunder-cluster --workers 2
--threads 1` and the gateway with its defaults. A session turns the camera about its up axis
(1.5 degrees an update, moving=True) for --seconds after a first second, whose frames (the
ladder learning its costs) are left out. It keeps every frame that answers a camera (the frame
echoes the update's client_time_ms) and reports fps, latency from update sent to frame received,
the rungs used (image size and core level), the time from the camera stopping (a still update)
to its refined frame (issue 18's "within 250 ms"), the time from moving again RESUME_AFTER_S
after that refined frame (while the still scene's accumulation renders) to the first frame that
answers a moving camera, and the footprint PSNR (`footprint_psnr`) of
--samples frames against the REST snapshot of the frame's camera (same size and transfer
function, PNG), the moving frame stretched to the viewport as the browser draws it (Catmull-Rom).

Time per moving frame by stage, from the frame's cluster statistics: plan; bricks in (waiting
for moved bricks), project and composite, the slowest worker's each; assemble and encode (the
coordinator's); the tile exchange (a worker's projection's end to the last batch for its
region, the slowest worker's); the cluster's whole frame, and "rest", its time outside those
stages (the messages between the processes); the gateway's own
time; the wait (latency less render and gateway time: the camera waiting for the frame before
it, and the sockets). Decode and draw in the
browser come from one short run of the real client in Chromium (headless, software WebGL), from
the client's own samples (window.rendasunder.samples). --sessions 1,4 also has four sessions
move at once (on the first dataset, at the first size), each's figures apart.
"""
import argparse
import asyncio
import math
import statistics
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np
import websockets

from common import (OUT, ROOT, command_text, decode_image, local_cluster, percentile, real_datasets,
                    stretch, write_csv)

sys.path.insert(0, str(ROOT / "tests" / "python"))
from gateway_harness import Gateway, rpb, spb  # noqa: E402
sys.path.insert(0, str(ROOT / "server"))
from gateway.session.quality import footprint_psnr  # noqa: E402  (the one the sessions learn by)

DATASETS = ("mricron_ch2better_t1", "nilearn_mni152_2009a_t1", "invesalius_cranium_ct")
UPDATES_PER_S = 60
DEGREES_PER_UPDATE = 1.5
SETTLE_S = 1.0
RESUME_AFTER_S = 0.1  # after the refined frame: the user moves again while the mean renders
STAGES = ("plan", "bricks_in", "project", "tile_exchange", "composite", "assemble", "encode",
          "rest", "cluster", "gateway", "wait")


def orbit(start, degrees):
    """The session's start camera turned `degrees` about its up axis through its centre."""
    c = np.array([start.center.x, start.center.y, start.center.z])
    e = np.array([start.eye.x, start.eye.y, start.eye.z]) - c
    k = np.array([start.up.x, start.up.y, start.up.z])
    k /= np.linalg.norm(k)
    a = math.radians(degrees)
    e = e * math.cos(a) + np.cross(k, e) * math.sin(a) + k * np.dot(k, e) * (1 - math.cos(a))
    cam = rpb.Camera()
    cam.CopyFrom(start)
    cam.eye.x, cam.eye.y, cam.eye.z = c + e
    return cam


def stage_times(f, latency_ms):
    """A moving frame's time by stage (STAGES, ms) from its cluster statistics."""
    s, workers = f.stats, f.stats.workers
    def worst(key):
        return max((key(w) for w in workers), default=math.nan)
    t = {"plan": s.plan_ms, "bricks_in": worst(lambda w: w.transfer_ms),
         "project": worst(lambda w: w.project_ms), "tile_exchange": worst(lambda w: w.exchange_ms),
         "composite": worst(lambda w: w.composite_ms),
         "assemble": s.assemble_ms, "encode": s.encode_ms, "cluster": s.ms, "gateway": f.gateway_ms,
         "wait": latency_ms - f.render_ms - f.gateway_ms}
    t["rest"] = (s.ms - s.plan_ms - worst(lambda w: w.transfer_ms + w.project_ms + w.exchange_ms
                                         + w.composite_ms) - s.assemble_ms - s.encode_ms)
    return t


async def drag(url, dataset, width, height, seconds, index):
    """One session dragging an orbit, then stopping: (the frames that answer a camera after the
    first second, frames a second over that time, the gateway's target fps, ms from the still
    camera sent to its refined frame received, ms from moving again to a frame of it)."""
    frames, errors = [], []
    still = {"sequence": 0, "refined_at": None}  # the still camera's, once sent
    resumed = {"sequence": 0, "at": None}  # the first camera moving again, and its frame's time
    async with websockets.connect(url, max_size=64 << 20) as ws:
        await ws.send(spb.ClientMessage(hello=spb.Hello(dataset=dataset, width=width, height=height))
                      .SerializeToString())
        info = spb.ServerMessage()
        while info.WhichOneof("body") != "session_info":
            info.ParseFromString(await ws.recv())
            if info.WhichOneof("body") == "error":
                raise RuntimeError(f"session refused: {info.error.message}")
        start = info.session_info.camera

        async def receive():
            while True:
                m = spb.ServerMessage()
                m.ParseFromString(await ws.recv())
                kind = m.WhichOneof("body")
                if kind == "error":
                    errors.append(m.error.message)
                elif kind == "frame" and resumed["sequence"] and m.frame.camera_sequence >= resumed["sequence"]:
                    if resumed["at"] is None:
                        resumed["at"] = time.perf_counter()
                elif kind == "frame" and still["sequence"] and m.frame.camera_sequence >= still["sequence"]:
                    if m.frame.refined and still["refined_at"] is None:
                        still["refined_at"] = time.perf_counter()
                elif kind == "frame" and m.frame.camera_sequence:
                    now = time.perf_counter()
                    frames.append((now, m.frame, now * 1e3 - m.frame.client_time_ms))

        async def send_camera(turn, sequence, moving):
            """The orbit's camera at `turn` updates, as update `sequence`."""
            await ws.send(spb.ClientMessage(camera=spb.CameraUpdate(
                camera=orbit(start, index * 23 + turn * DEGREES_PER_UPDATE), moving=moving,
                sequence=sequence, client_time_ms=time.perf_counter() * 1e3)).SerializeToString())

        receiver = asyncio.create_task(receive())
        t0 = time.perf_counter()
        seq = 0
        while time.perf_counter() < t0 + seconds:
            seq += 1
            await send_camera(seq, seq, True)
            await asyncio.sleep(max(0.0, t0 + seq / UPDATES_PER_S - time.perf_counter()))
        elapsed = time.perf_counter() - t0
        # The user stops: the camera where it was, still; the refined frame should follow soon.
        still["sequence"] = seq + 1
        stopped = time.perf_counter()
        await send_camera(seq, seq + 1, False)
        while still["refined_at"] is None and time.perf_counter() < stopped + 10 and not receiver.done():
            await asyncio.sleep(0.005)
        # The user moves on soon after: the first moving frame should not wait for the mean.
        await asyncio.sleep(RESUME_AFTER_S)
        resumed["sequence"] = seq = seq + 2
        moved = time.perf_counter()
        while resumed["at"] is None and time.perf_counter() < moved + 10 and not receiver.done():
            await send_camera(seq, seq, True)
            await asyncio.sleep(1 / UPDATES_PER_S)
            seq += 1
        if receiver.done():  # the connection failed: say why
            receiver.result()
        receiver.cancel()
    refine_ms = math.nan if still["refined_at"] is None else (still["refined_at"] - stopped) * 1e3
    resume_ms = math.nan if resumed["at"] is None else (resumed["at"] - moved) * 1e3
    if errors:
        print(f"  session {index}: {len(errors)} errors, e.g. {errors[0]}", flush=True)
    settled = [(f, lat) for at, f, lat in frames if at - t0 >= SETTLE_S]
    return (settled, len(settled) / (elapsed - SETTLE_S), info.session_info.target_fps, refine_ms,
            resume_ms)


def camera_json(c):
    v = lambda p: [p.x, p.y, p.z]  # noqa: E731
    return {"eye": v(c.eye), "center": v(c.center), "up": v(c.up), "fov": c.fov_deg,
            "ortho_height": c.ortho_height, "near": c.near}


def judge(gw, dataset, preset, frames, width, height, samples, keep):
    """(footprint PSNRs of up to `samples` frames spread over the run, the stills' render ms);
    the worst pair goes to `keep`_{moving,still}.png."""
    picks = sorted({round(i) for i in np.linspace(0, len(frames) - 1, min(samples, len(frames)))})
    psnrs, still_ms, worst = [], [], None
    for i in picks:
        f = frames[i][0]
        r = gw.post(f"/api/v1/datasets/{dataset}/snapshot",
                    json={"camera": camera_json(f.camera), "tf": preset, "width": width,
                          "height": height, "format": "png"})
        r.raise_for_status()
        still_ms.append(float(r.headers["X-Render-Ms"]))
        moving, still = stretch(decode_image(f.image), width, height), decode_image(r.content)
        psnrs.append(footprint_psnr(moving, still))
        if worst is None or psnrs[-1] < worst[0]:
            worst = (psnrs[-1], moving, still)
    if worst:
        from PIL import Image
        keep.parent.mkdir(parents=True, exist_ok=True)
        for name, image in (("moving", worst[1]), ("still", worst[2])):
            Image.fromarray(image).save(f"{keep}_{name}.png")
    return psnrs, still_ms


def run(gw, dataset, preset, width, height, sessions, a):
    """One run: `sessions` sessions dragging at once; a row of figures per session."""
    async def all_sessions():
        return await asyncio.gather(*[drag(gw.ws_url, dataset, width, height, a.seconds + SETTLE_S, i)
                                      for i in range(sessions)])
    results = asyncio.run(all_sessions())
    rows = []
    for i, (frames, fps, target, refine_ms, resume_ms) in enumerate(results):
        keep = OUT / "motion" / (f"{dataset}_{width}x{height}_worst" if sessions == 1 else
                                 f"{dataset}_{width}x{height}_session{i + 1}of{sessions}_worst")
        psnrs, still_ms = judge(gw, dataset, preset, frames, width, height,
                                math.ceil(a.samples / sessions), keep)
        lat = [lat for _, lat in frames]
        rungs = Counter(f"{f.width}x{f.height} L{f.resolution_level}" for f, _ in frames)
        times = [stage_times(f, lat) for f, lat in frames]
        row = {"dataset": dataset, "viewport": f"{width}x{height}", "sessions": sessions,
               "session": i, "target_fps": target, "frames": len(frames), "fps": fps,
               "latency_p50_ms": percentile(lat, 50), "latency_p95_ms": percentile(lat, 95),
               "rungs": ", ".join(f"{k} x{n}" for k, n in rungs.most_common()),
               "psnr_median_db": statistics.median(psnrs) if psnrs else math.nan,
               "psnr_worst_db": min(psnrs, default=math.nan), "psnr_samples": len(psnrs),
               "still_ms_median": statistics.median(still_ms) if still_ms else math.nan,
               "refine_ms": refine_ms, "resume_ms": resume_ms}
        for s in STAGES:
            row[f"{s}_ms"] = (math.nan if not times
                              else statistics.median(t[s] for t in times))
        rows.append(row)
        print(f"  {dataset} {width}x{height}, session {i + 1}/{sessions}: {fps:.1f} fps, latency p50 "
              f"{row['latency_p50_ms']:.0f} p95 {row['latency_p95_ms']:.0f} ms, PSNR median "
              f"{row['psnr_median_db']:.1f} worst {row['psnr_worst_db']:.1f} dB; {row['rungs']}", flush=True)
    return rows


def browser(gw, dataset, size, seconds):
    """Decode and draw per frame in the real client (Chromium): the client's own samples."""
    from client import drag as drag_mouse, open_client  # bench/client.py
    from playwright.sync_api import sync_playwright
    w, h = map(int, size.split("x"))
    with sync_playwright() as pw:
        ctx, page = open_client(pw, gw, dataset, w, h)
        drag_mouse(page, w, h, seconds)
        s = page.evaluate("window.rendasunder.samples")
        ctx.close()
    both = [x["decodeMs"] + x["drawMs"] for x in s]
    return {"dataset": dataset, "viewport": size, "frames": len(s), "fps": len(s) / seconds,
            "decode_p50_ms": percentile([x["decodeMs"] for x in s], 50),
            "draw_p50_ms": percentile([x["drawMs"] for x in s], 50),
            "decode_draw_p50_ms": percentile(both, 50), "decode_draw_p95_ms": percentile(both, 95)}


def table(rows, client):
    print("\n| dataset, viewport | sessions | fps | latency p50 / p95 ms | rungs used (frames) | "
          "footprint PSNR median (worst) dB | still ms | refined after stop ms | moving again ms |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        who = f"{r['session'] + 1} of {r['sessions']}" if r["sessions"] > 1 else "1"
        print(f"| {r['dataset']}, {r['viewport']} | {who} | {r['fps']:.1f} | {r['latency_p50_ms']:.0f} / "
              f"{r['latency_p95_ms']:.0f} | {r['rungs']} | {r['psnr_median_db']:.1f} "
              f"({r['psnr_worst_db']:.1f}) | {r['still_ms_median']:.0f} | {r['refine_ms']:.0f} | "
              f"{r['resume_ms']:.0f} |")
    print("\nTime per moving frame by stage, medians in ms (project, bricks in and composite: the "
          "slowest worker's; rest: the cluster's time outside the reported stages):\n")
    print("| dataset, viewport | sessions | " + " | ".join(s.replace("_", " ") for s in STAGES) +
          " | browser decode + draw |")
    print("|---|---|" + "---|" * (len(STAGES) + 1))
    for r in rows:
        if r["session"]:
            continue
        b = (f"{client['decode_draw_p50_ms']:.1f}" if client and r["sessions"] == 1 and
             (client["dataset"], client["viewport"]) == (r["dataset"], r["viewport"]) else "")
        cells = ["n/a" if math.isnan(r[f"{s}_ms"]) else f"{r[f'{s}_ms']:.1f}" for s in STAGES]
        print(f"| {r['dataset']}, {r['viewport']} | {r['sessions']} | " + " | ".join(cells) + f" | {b} |")
    if client:
        print(f"\nBrowser ({client['dataset']}, {client['viewport']} window): {client['fps']:.1f} frames "
              f"drawn a second; decode p50 {client['decode_p50_ms']:.1f} ms, draw p50 {client['draw_p50_ms']:.1f} ms, "
              f"decode + draw p50 {client['decode_draw_p50_ms']:.1f} p95 {client['decode_draw_p95_ms']:.1f} ms")


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--datasets", default=",".join(DATASETS),
                   help="ids in ../shared/data (those missing are left out; none: the bundled CT head)")
    p.add_argument("--sizes", default="800x600,1920x1080")
    p.add_argument("--seconds", type=float, default=10, help="of dragging per run, after the first")
    p.add_argument("--samples", type=int, default=30, help="frames per run judged against the still")
    p.add_argument("--sessions", default="1,4",
                   help="sessions at once; above 1, on the first dataset at the first size only")
    p.add_argument("--browser-size", default="1920x1080", help="window of the Chromium run ('' : none)")
    p.add_argument("--browser-seconds", type=float, default=5)
    p.add_argument("--quick", action="store_true",
                   help="the first dataset, one session, 4 s, 12 samples, 3 s in the browser")
    a = p.parse_args()
    if a.quick:
        a.datasets, a.sessions, a.seconds, a.samples, a.browser_seconds = (
            a.datasets.split(",")[0], "1", 4, 12, 3)
    metas = real_datasets(a.datasets.split(","))
    sizes = [tuple(map(int, s.split("x"))) for s in a.sizes.split(",")]
    counts = [int(n) for n in a.sessions.split(",")]
    rows, client = [], None
    t0 = time.time()
    for k, meta in enumerate(metas):
        dataset = meta.parent.name
        with local_cluster(meta) as (work, data, coordinator):
            gw = Gateway(work, coordinator, data, dataset=dataset,
                         env={"RENDASUNDER_CLIENT": str(ROOT / "client-web" / "dist")})
            try:
                preset = gw.get(f"/api/v1/datasets/{dataset}").json()["default_preset"]
                for w, h in sizes:  # warm: the workers read their bricks
                    gw.get(f"/api/v1/datasets/{dataset}/snapshot?width={w}&height={h}&tf={preset}")
                # Several sessions at once run on the first dataset at the first size only.
                for n, (w, h) in [(n, size) for n in counts for size in sizes
                                  if n == 1 or (k == 0 and size == sizes[0])]:
                    rows += run(gw, dataset, preset, w, h, n, a)
                if k == 0 and a.browser_size:
                    client = browser(gw, dataset, a.browser_size, a.browser_seconds)
            finally:
                gw.stop()
    table(rows, client)
    write_csv(OUT / "motion.csv", rows, list(rows[0]))
    if client:
        write_csv(OUT / "motion_browser.csv", [client], list(client))
    print(f"\n{time.time() - t0:.0f} s; target fps {rows[0]['target_fps']:g} (the gateway's default); "
          f"CSV {(OUT / 'motion.csv').relative_to(ROOT)}, worst frames in {(OUT / 'motion').relative_to(ROOT)}/")
    print("reproduce: " + command_text([sys.executable, str(Path(__file__)), *sys.argv[1:]]))


if __name__ == "__main__":
    main()

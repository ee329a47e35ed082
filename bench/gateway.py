"""End-to-end figures of the gateway (issue 5): camera update sent to frame received (p50, p95,
p99) and frames per second, for 1, 4 and 16 live sessions at 800x600 on the largest real dataset,
and the gateway's own time per frame.

Each session is a WebSocket client like the browser: it says hello with an 800x600 viewport and
then moves the camera round the volume at 60 camera updates a second (moving=True), as a mouse
drag does. A frame answers the newest camera the gateway had when it asked the cluster; latency
is from sending that camera update to receiving its frame. The cluster is 2 workers with 1 thread
each (this machine has 2 cores).
"""
import argparse
import asyncio
import json
import math
import statistics
import sys
import time
from pathlib import Path

import websockets

from common import OUT, ROOT, command_text, largest_real_dataset, local_cluster, percentile, write_csv

sys.path.insert(0, str(ROOT / "tests" / "python"))
from gateway_harness import Gateway, spb, camera as make_camera  # noqa: E402


async def session(url, dataset, centre, radius, seconds, index, width, height):
    frames, errors = [], []
    async with websockets.connect(url, max_size=64 << 20) as ws:
        await ws.send(spb.ClientMessage(hello=spb.Hello(dataset=dataset, width=width, height=height)).SerializeToString())
        sent = {}

        async def drive():
            seq, t_end = 0, time.perf_counter() + seconds
            while time.perf_counter() < t_end:
                seq += 1
                az = math.radians(index * 23 + seq * 1.5)
                eye = (centre[0] + radius * math.sin(az), centre[1], centre[2] + radius * math.cos(az))
                now = time.perf_counter() * 1e3
                sent[seq] = now
                await ws.send(spb.ClientMessage(camera=spb.CameraUpdate(
                    camera=make_camera(eye, centre, (0, 1, 0)), moving=True, sequence=seq,
                    client_time_ms=now)).SerializeToString())
                await asyncio.sleep(1 / 60)

        async def receive():
            while True:
                m = spb.ServerMessage()
                m.ParseFromString(await ws.recv())
                if m.WhichOneof("body") == "error":
                    errors.append(m.error.message)
                if m.WhichOneof("body") == "frame" and m.frame.camera_sequence:
                    f = m.frame
                    frames.append({"latency_ms": time.perf_counter() * 1e3 - f.client_time_ms,
                                   "gateway_ms": f.gateway_ms, "render_ms": f.render_ms,
                                   "level": f.resolution_level, "scale": f.scale,
                                   "refined": f.refined,
                                   "bytes": len(f.image), "at": time.perf_counter()})

        receiver = asyncio.create_task(receive())
        t0 = time.perf_counter()
        await drive()
        receiver.cancel()
        elapsed = time.perf_counter() - t0
    # Frames in the first second are the ladder learning the costs: left out.
    settled = [f for f in frames if f["at"] - t0 >= 1.0]
    if errors:
        print(f"  session {index}: {len(errors)} errors, e.g. {errors[0]}", flush=True)
    return settled, len(settled) / max(elapsed - 1.0, 1e-9)


async def run_sessions(url, n, dataset, centre, radius, seconds, width, height):
    return await asyncio.gather(*[session(url, dataset, centre, radius, seconds, i, width, height)
                                  for i in range(n)])


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--sessions", default="1,4,16")
    p.add_argument("--seconds", type=float, default=10)
    p.add_argument("--size", default="800x600")
    p.add_argument("--in-flight", default="1,2", help="frames in flight per session to compare")
    p.add_argument("--target-fps", type=float, default=20,
                   help="the frame rate the sessions' dynamic resolution holds (1: full resolution)")
    a = p.parse_args()
    width, height = map(int, a.size.split("x"))
    meta = largest_real_dataset()
    dataset = meta.parent.name
    m = json.loads(meta.read_text())
    spacing = m.get("spacing_mm", m.get("spacing", [1, 1, 1]))
    hi = [(d - 1) * s for d, s in zip(m["dims"], spacing)]
    centre = [h / 2 for h in hi]
    radius = 1.1 * math.dist(hi, (0, 0, 0))  # 2.2 half diagonals, the session's default view

    rows = []
    with local_cluster(meta) as (work, data, coordinator):
        for in_flight in [int(x) for x in a.in_flight.split(",")]:
            gw = Gateway(work, coordinator, data, dataset=dataset,
                         env={"RENDASUNDER_IN_FLIGHT": str(in_flight),
                              "RENDASUNDER_TARGET_FPS": str(a.target_fps)})
            try:
                for n in [int(x) for x in a.sessions.split(",")]:
                    results = asyncio.run(run_sessions(gw.ws_url, n, dataset, centre, radius,
                                                       a.seconds + 1, width, height))
                    frames = [f for fr, _ in results for f in fr]
                    fps = [r for _, r in results]
                    lat = [f["latency_ms"] for f in frames]
                    row = {"sessions": n, "in_flight": in_flight, "target_fps": a.target_fps,
                           "frames": len(frames),
                           "fps_per_session": statistics.mean(fps), "fps_min_session": min(fps),
                           "fps_total": sum(fps),
                           "latency_p50_ms": percentile(lat, 50), "latency_p95_ms": percentile(lat, 95),
                           "latency_p99_ms": percentile(lat, 99),
                           "gateway_p50_ms": percentile([f["gateway_ms"] for f in frames], 50),
                           "gateway_p95_ms": percentile([f["gateway_ms"] for f in frames], 95),
                           "refined_share": statistics.mean(f["refined"] for f in frames) if frames else 0,
                           "mean_scale": statistics.mean(f["scale"] for f in frames) if frames else 0,
                           "mean_level": statistics.mean(f["level"] for f in frames) if frames else 0,
                           "kbytes_per_frame": statistics.mean(f["bytes"] for f in frames) / 1e3 if frames else 0}
                    rows.append(row)
                    print(f"{n:2d} sessions, {in_flight} in flight: {row['fps_per_session']:.1f} fps/session "
                          f"(min {row['fps_min_session']:.1f}, total {row['fps_total']:.1f}); latency p50 "
                          f"{row['latency_p50_ms']:.0f} p95 {row['latency_p95_ms']:.0f} p99 "
                          f"{row['latency_p99_ms']:.0f} ms; gateway p50 {row['gateway_p50_ms']:.2f} ms "
                          f"p95 {row['gateway_p95_ms']:.2f} ms; mean scale {row['mean_scale']:.2f}, "
                          f"level {row['mean_level']:.1f}, {row['kbytes_per_frame']:.0f} kB/frame", flush=True)
            finally:
                gw.stop()
    out = OUT / "gateway.csv"
    write_csv(out, rows, list(rows[0]))
    print(f"dataset {dataset} {m['dims']}, {a.size}, target {a.target_fps:g} fps; CSV {out.relative_to(ROOT)}")
    print("reproduce: " + command_text([sys.executable, str(Path(__file__)), *sys.argv[1:]]))


if __name__ == "__main__":
    main()

"""Chapter 6 reproduced on the render cluster: typicalview through rendasunder-cluster with 2 and
4 workers (1 thread each), on the largest real dataset and on a synthetic 1 GiB brick store, for replication factors R in {1, N/2, N} and load-balancing thresholds
{0.65, 0.80, 0.90, 0.95}: average brick-transfer bytes and tile-transfer bytes per frame, measured
load balance and frame time (shaped like the thesis' Figs. 6.5, 6.9, 6.14 and 6.19), the
coordinator's overhead per frame (planning and encoding), and a per-frame plot of one setting.
"""

import argparse
import json
import shlex
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from common import OUT, RENDER, ROOT, largest_real_dataset, plot, synthetic_store, write_csv

CLUSTER = ROOT / "build" / "bin" / "rendasunder-cluster"


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def run(data, dataset, workers, replication, threshold, frames, size):
    port = free_port()
    cluster = subprocess.Popen([str(CLUSTER), "--workers", str(workers), "--threads", "1",
                                "--replication", str(replication), "--lb-threshold",
                                str(threshold), "--data", str(data), "--port", str(port)],
                               stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    cmd = [str(RENDER), "--coordinator", f"tcp://127.0.0.1:{port}", "--dataset", dataset,
           "--data", str(data), "--suite", "typicalview", "--frames", str(frames), "--size", size,
           "--tf", "grayscale", "--stats",
           "--timeout", "60"]
    try:
        for _ in range(100):  # until every worker has joined
            probe = subprocess.run([*cmd[:7], "--size", "8x8", "--out", str(OUT / "probe.png"),
                                    "--timeout", "2"], capture_output=True)
            if probe.returncode == 0:
                break
            time.sleep(0.2)
        time.sleep(0.5)
        out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
    finally:
        cluster.terminate()
        cluster.wait(timeout=10)
    return cmd, [json.loads(line) for line in out.splitlines()]


def main():
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--frames", type=int, default=150)
    parser.add_argument("--size", default="800x600")
    parser.add_argument("--workers", type=int, nargs="*", default=[2, 4])
    parser.add_argument("--synthetic", type=int, default=1024,
                        help="edge of the synthetic volume (1024: 1 GiB); 0 for none")
    args = parser.parse_args()
    OUT.mkdir(parents=True, exist_ok=True)
    folders = [largest_real_dataset().parent]
    if args.synthetic:
        folders.append(synthetic_store(f"blobs{args.synthetic}", args.synthetic))
    rows, per_frame = [], {}
    for folder in folders:
        rows += tables(folder, args, per_frame)
    write_csv(OUT / "chapter6.csv", rows, list(rows[0].keys()))
    plot(OUT / "chapter6_balance.png", "Measured load balance over typicalview, R=1, "
         "threshold 0.80 (cf. thesis Fig. 6.10)", "load balance", per_frame)
    return 0


def tables(folder, args, per_frame):
    with tempfile.TemporaryDirectory() as tmp:
        data = Path(tmp)
        (data / folder.name).symlink_to(folder)
        rows = []
        print(f"chapter 6: {folder.name}, typicalview {args.frames} frames at {args.size}, "
              "1 thread per worker")
        print("| workers | R | threshold | brick bytes/frame | tile bytes/frame | measured balance "
              "| estimated balance | frame ms | plan ms | encode ms |")
        print("|---|---|---|---|---|---|---|---|---|---|")
        for n in args.workers:
            for r in sorted({1, max(1, n // 2), n}):
                for threshold in (0.65, 0.80, 0.90, 0.95):
                    cmd, frames = run(data, folder.name, n, r, threshold, args.frames, args.size)
                    mean = lambda k: statistics.mean(f[k] for f in frames)
                    row = {"dataset": folder.name, "workers": n, "replication": r, "threshold": threshold,
                           "brick_bytes": mean("brick_bytes"), "tile_bytes": mean("tile_bytes"),
                           "measured_balance": mean("measured_balance"),
                           "estimated_balance": mean("estimated_balance"), "ms": mean("ms"),
                           "plan_ms": mean("plan_ms"), "encode_ms": mean("encode_ms")}
                    rows.append(row)
                    print(f"| {n} | {r} | {threshold:.2f} | {row['brick_bytes']:.0f} | "
                          f"{row['tile_bytes']:.0f} | {row['measured_balance']:.3f} | "
                          f"{row['estimated_balance']:.3f} | {row['ms']:.1f} | "
                          f"{row['plan_ms']:.2f} | {row['encode_ms']:.2f} |")
                    if r == 1 and threshold == 0.80:
                        per_frame[f"{folder.name}, {n} workers"] = ([f["frame"] for f in frames],
                                                     [f["measured_balance"] for f in frames])
        print(f"  command of each run: {shlex.join(cmd[:1])} ... (see bench/chapter6.py)")
    return rows


if __name__ == "__main__":
    sys.exit(main())

"""A volume larger than any one worker (thesis §6.4.8), with and without multiresolution (§8.1).

A deterministic synthetic volume of blobs, 1626^3 uint8 (4.0 GiB), is generated and ingested into
a brick store once (cached in build/bench/data). Four workers of one thread each, every one
limited to 1.5 GiB (`--memory-budget`), render typicalview at 800x600 through
`rendasunder-cluster` with replication 1: no worker can hold the volume, together they do. The
same frames again with `--multires`, and the PSNR of those frames against the full-resolution
ones. Each worker's peak memory is sampled while the frames render.
"""

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

from common import DATA, OUT, RENDER, command_text, synthetic_store, write_csv

CLUSTER = RENDER.parent / "rendasunder-cluster"


def run(dataset, args, multires, frames_dir):
    port = 7600 + os.getpid() % 300 * 2
    cluster = subprocess.Popen([str(CLUSTER), "--workers", str(args.workers), "--threads", "1",
                                "--replication", "1", "--memory-budget", str(args.budget),
                                "--lb-threshold", str(args.threshold),
                                "--data", str(DATA), "--port", str(port)],
                               stdout=subprocess.DEVNULL, stderr=open(OUT / "large_cluster.log", "w"))
    cmd = [str(RENDER), "--coordinator", f"tcp://127.0.0.1:{port}", "--dataset", dataset,
           "--data", str(DATA), "--suite", "typicalview", "--frames", str(args.frames),
           "--size", args.size, "--tf", "grayscale", "--stats", "--timeout", "120",
           "--out", str(frames_dir / "f%03d.png")] + (["--multires"] if multires else [])
    try:
        for _ in range(300):  # until every worker has joined and the store is open
            probe = subprocess.run([*cmd[:7], "--size", "8x8", "--out", str(OUT / "probe.png"),
                                    "--timeout", "5"], capture_output=True)
            if probe.returncode == 0:
                break
            if cluster.poll() is not None:
                sys.exit(f"the cluster exited: see {OUT / 'large_cluster.log'}")
            time.sleep(0.5)
        shutil.rmtree(frames_dir, ignore_errors=True)  # no frames of an earlier run
        frames_dir.mkdir(parents=True, exist_ok=True)
        peak = PeakMemory(port)
        r = subprocess.run(cmd, capture_output=True, text=True)
        peak.stop()
        if r.returncode != 0:
            sys.exit(f"{command_text(cmd)} failed:\n{r.stderr}")
        out = r.stdout
        memory = peak.peak
    finally:
        cluster.terminate()
        cluster.wait(timeout=20)
    return cmd, [json.loads(line) for line in out.splitlines()], memory


def worker_pids(port):
    return subprocess.run(["pgrep", "-f", f"rendasunder-worker --coordinator tcp://127.0.0.1:{port + 1}"],
                          capture_output=True, text=True).stdout.split()


def anonymous_resident(pid):
    """A process's anonymous resident bytes: its bricks and buffers, not the mapped store's pages
    (page cache the kernel may drop)."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("RssAnon:"):
                return int(line.split()[1]) * 1024
    except FileNotFoundError:
        pass
    return 0


class PeakMemory:
    """The largest anonymous resident memory each worker reaches, sampled every 50 ms while the
    frames render (a worker's end state hides what bricks in transit cost on the way)."""

    def __init__(self, port):
        self.pids = worker_pids(port)
        self.peaks, self.done = dict.fromkeys(self.pids, 0), threading.Event()
        self.thread = threading.Thread(target=self.sample, daemon=True)
        self.thread.start()

    def sample(self):
        while not self.done.wait(0.05):
            for pid in self.pids:
                self.peaks[pid] = max(self.peaks[pid], anonymous_resident(pid))

    def stop(self):
        self.done.set()
        self.thread.join()

    @property
    def peak(self):
        return list(self.peaks.values())


def psnr(a, b):
    mse = np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2)
    return float("inf") if mse == 0 else 10 * np.log10(255.0 ** 2 / mse)


def read_png(path):
    import matplotlib.image
    return (matplotlib.image.imread(path)[..., :3] * 255 + 0.5).astype(np.uint8)


def main():
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--size", default="800x600")
    parser.add_argument("--frames", type=int, default=150)
    parser.add_argument("--edge", type=int, default=1626, help="voxels per axis (1626: 4.0 GiB)")
    parser.add_argument("--workers", type=int, default=4)
    parser.add_argument("--threshold", type=float, default=0.8, help="load-balance threshold")
    parser.add_argument("--budget", type=int, default=3 << 29, help="bytes per worker (1.5 GiB)")
    args = parser.parse_args()
    name = f"blobs{args.edge}"
    print(f"large volume: {name} ({args.edge ** 3 / 2 ** 30:.2f} GiB), {args.workers} workers x 1 "
          f"thread, {args.budget / 2 ** 30:.2f} GiB each, threshold {args.threshold}, typicalview "
          f"{args.frames} frames at {args.size}")
    store = synthetic_store(name, args.edge)
    levels = len(json.loads((store / "meta.json").read_text())["levels"])
    rows, images = [], {}
    for multires in (False, True):
        frames_dir = OUT / f"large_{'multires' if multires else 'full'}"
        cmd, frames, memory = run(name, args, multires, frames_dir)
        images[multires] = frames_dir
        mean = lambda k: statistics.mean(f[k] for f in frames)
        row = {"multiresolution": multires, "frames": len(frames), "ms": mean("ms"),
               "median_ms": statistics.median(f["ms"] for f in frames),
               "brick_bytes": mean("brick_bytes"), "tile_bytes": mean("tile_bytes"),
               "measured_balance": mean("measured_balance"), "first_ms": frames[0]["ms"],
               "encode_ms": mean("encode_ms"), "bricks_moved": mean("bricks_moved"),
               "bricks_moved_max": max(f["bricks_moved"] for f in frames),
               "worker_peak_gib": max(memory, default=0) / 2 ** 30}
        rows.append(row)
        write_csv(OUT / f"large_frames_{'multires' if multires else 'full'}.csv", frames,
                  ["frame", "ms", "bricks_moved", "brick_bytes", "measured_balance"])
        print(f"  {'multires' if multires else 'full    '}: mean {row['ms']:.0f} ms/frame "
              f"(median {row['median_ms']:.0f}, first {row['first_ms']:.0f}), bricks moved "
              f"{row['brick_bytes'] / 2 ** 20:.1f} MiB/frame ({row['bricks_moved']:.1f} bricks, at most "
              f"{row['bricks_moved_max']}), tiles {row['tile_bytes'] / 2 ** 20:.1f} "
              f"MiB/frame, balance {row['measured_balance']:.3f}, largest worker "
              f"peak {row['worker_peak_gib']:.2f} GiB (anonymous resident, sampled every 50 ms)")
        print(f"    command: {command_text(cmd)}")
    values = [psnr(read_png(p), read_png(images[True] / p.name))
              for p in sorted(images[False].glob("f*.png"))]
    finite = [v for v in values if np.isfinite(v)]
    print(f"  multires against full resolution ({levels} levels in the store): PSNR median "
          f"{statistics.median(finite) if finite else float('inf'):.1f} dB, min "
          f"{min(finite) if finite else float('inf'):.1f} dB over {len(values)} frames "
          f"({len(values) - len(finite)} identical)")
    rows[1]["psnr_median"] = statistics.median(finite) if finite else float("inf")
    write_csv(OUT / "large.csv", rows, list(rows[1].keys()))
    return 0


if __name__ == "__main__":
    sys.exit(main())

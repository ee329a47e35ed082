"""Chapter 4 in miniature: time per sample over the axisorbit suite, one brick versus auto bricks.

One thread, early termination off, 400x300, as in the thesis' single-processor experiments. Prints
the median time per sample of each configuration, the max/min ratio across the orbit (the view
dependence that bricking is meant to remove) and the command for each run. Writes a CSV per run to
build/bench/.
"""

import argparse
import csv
import json
import os
import shlex
import statistics
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RENDER = ROOT / "build" / "bin" / "rendasunder-render"


def largest_dataset():
    """The largest real volume in ../shared/data, else the bundled CT head."""
    shared = ROOT.parent / "shared" / "data"
    metas = sorted(shared.glob("*/meta.json")) if shared.is_dir() else []
    if metas:
        return max(metas, key=lambda m: json.loads(m.read_text())["bytes"])
    return ROOT / "data" / "invesalius_cranium_ct" / "meta.json"


def run(meta, bricks, frames, threads):
    cmd = [str(RENDER), "--meta", str(meta), "--suite", "axisorbit", "--frames", str(frames),
           "--size", "400x300", "--threads", str(threads), "--ert", "1", "--bricks", bricks,
           "--partition", "object-blocked", "--tf", "grayscale", "--stats"]
    out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
    return cmd, [json.loads(line) for line in out.splitlines()]


def main():
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--frames", type=int, default=int(os.environ.get("BENCH_FRAMES", 132)))
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--meta", type=Path, default=None)
    args = parser.parse_args()
    meta = args.meta or largest_dataset()
    out_dir = ROOT / "build" / "bench"
    out_dir.mkdir(parents=True, exist_ok=True)
    print(f"axisorbit: {meta.parent.name}, {args.frames} frames, 400x300, "
          f"{args.threads} thread(s), ERT off")
    for bricks in ("whole", "auto"):
        cmd, frames = run(meta, bricks, args.frames, args.threads)
        ns = [f["ns_per_sample"] for f in frames]
        path = out_dir / f"axisorbit_{meta.parent.name}_{bricks}.csv"
        with path.open("w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["frame", "ms", "samples", "ns_per_sample", "bricks"])
            for fr in frames:
                w.writerow([fr["frame"], fr["ms"], fr["samples"], fr["ns_per_sample"],
                            fr["bricks"]])
        print(f"  bricks={bricks:5s} ({frames[0]['bricks']} bricks of edge "
              f"{frames[0]['brick_edge']}): median {statistics.median(ns):.2f} ns/sample, "
              f"max/min {max(ns) / min(ns):.2f}, median frame "
              f"{statistics.median(f['ms'] for f in frames):.1f} ms -> {path.relative_to(ROOT)}")
        print(f"    command: {shlex.join(cmd)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""What the tricubic filter (`--filter tricubic`) costs and what it changes, on the CT head (its
slices 1.5 mm apart, 0.96 mm within them) and the MRI: four views of the axisorbit suite at
640x480, shaded (the bone preset on the CT, grayscale on the MRI), in one process on 2 threads,
each a still of ACCUMULATE jittered frames (without sampling grain, as the gateway's refined
frames are). Per view the still's time by the default (trilinear, packet kernel), by the scalar
kernel with trilinear samples, and with tricubic ones; and the picture's roughness, the mean
absolute Laplacian of its luminance over the volume's footprint (steps at the slices, facets of
trilinear gradients), tricubic against trilinear, with the footprint PSNR between the two. The
three settings run in turn in each round; each time is the fastest over the rounds.

  bench/filters.py [--rounds 2] [--size 640x480] [--accumulate 4]
"""
import argparse
import json
import statistics
import subprocess
import sys

import numpy as np
from PIL import Image

from common import OUT, RENDER, command_text, real_datasets, write_csv

VIEWS = {"invesalius_cranium_ct": ["--tf", "bone"], "mricron_ch2better_t1": ["--tf", "grayscale"]}
SETTINGS = {"trilinear": [], "scalar": ["--no-packets"], "tricubic": ["--filter", "tricubic"]}


def render(meta, name, setting, size, accumulate):
    """The four views: their times (ms) and images, and the command."""
    out = OUT / f"filters_{name}_{setting}_%d.png"
    cmd = [str(RENDER), "--meta", str(meta), *VIEWS[name], "--shading", "--size", size, "--threads",
           "2", "--suite", "axisorbit", "--frames", "4", "--accumulate", str(accumulate), "--out",
           str(out), "--stats", *SETTINGS[setting]]
    done = subprocess.run(cmd, check=True, capture_output=True, text=True)
    ms = [json.loads(line)["ms"] for line in done.stdout.splitlines()]
    images = [np.asarray(Image.open(str(out).replace("%d", f"{i:d}")).convert("RGB"), dtype=np.float64)
              for i in range(1, 5)]
    return ms, images, cmd


def luminance(rgb):
    return rgb @ np.array([0.2126, 0.7152, 0.0722])


def roughness(rgb, footprint):
    y = luminance(rgb)
    lap = np.abs(4 * y[1:-1, 1:-1] - y[:-2, 1:-1] - y[2:, 1:-1] - y[1:-1, :-2] - y[1:-1, 2:])
    return float(lap[footprint[1:-1, 1:-1]].mean())


def psnr(a, b, footprint):
    mse = float(((a - b) ** 2)[footprint].mean())
    return float("inf") if mse == 0 else 10 * np.log10(255 ** 2 / mse)


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--rounds", type=int, default=2)
    p.add_argument("--size", default="640x480")
    p.add_argument("--accumulate", type=int, default=4)
    a = p.parse_args()
    OUT.mkdir(parents=True, exist_ok=True)
    rows, commands = [], []
    for meta in real_datasets(list(VIEWS)):
        name = meta.parent.name
        best, images = {}, {}
        for _ in range(a.rounds):
            for setting in SETTINGS:
                ms, images[setting], cmd = render(meta, name, setting, a.size, a.accumulate)
                best[setting] = [min(x, y) for x, y in zip(best.get(setting, ms), ms)]
                if len(commands) < len(SETTINGS) * len(VIEWS) and cmd not in commands:
                    commands.append(cmd)
        for view in range(4):
            lin, cub = images["trilinear"][view], images["tricubic"][view]
            footprint = (lin.max(axis=2) > 0) | (cub.max(axis=2) > 0)
            rows.append({"dataset": name, "view": view + 1,
                         **{f"{s}_ms": best[s][view] for s in SETTINGS},
                         "rough_trilinear": roughness(lin, footprint),
                         "rough_tricubic": roughness(cub, footprint),
                         "psnr_db": psnr(lin, cub, footprint)})
    print(f"\nThe tricubic filter, {a.size}, shaded, stills of {a.accumulate} jittered frames, "
          f"fastest of {a.rounds} rounds (ms):")
    print("| dataset | view | trilinear (default) | scalar trilinear | tricubic | tricubic / default "
          "| roughness trilinear | tricubic | PSNR tricubic vs trilinear dB |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['dataset']} | {r['view']} | {r['trilinear_ms']:.1f} | {r['scalar_ms']:.1f} | "
              f"{r['tricubic_ms']:.1f} | {r['tricubic_ms'] / r['trilinear_ms']:.1f}x | "
              f"{r['rough_trilinear']:.2f} | {r['rough_tricubic']:.2f} | {r['psnr_db']:.1f} |")
    for name in VIEWS:
        mine = [r for r in rows if r["dataset"] == name]
        if mine:
            print(f"{name}: tricubic {statistics.median(r['tricubic_ms'] / r['trilinear_ms'] for r in mine):.1f}x "
                  f"the default's time, {statistics.median(r['tricubic_ms'] / r['scalar_ms'] for r in mine):.1f}x "
                  f"the scalar kernel's; roughness "
                  f"{statistics.median(r['rough_tricubic'] / r['rough_trilinear'] for r in mine):.2f}x")
    write_csv(OUT / "filters.csv", rows, list(rows[0]))
    print(f"\nreproduce: bench/filters.py --rounds {a.rounds} --size {a.size} --accumulate {a.accumulate}")
    for cmd in commands:
        print(f"  {command_text(cmd)}")
    print(f"images: {OUT}/filters_*.png")


if __name__ == "__main__":
    sys.exit(main())

"""Chapter 4 reproduced: time per sample over the axisorbit suite versus brick size (Fig. 4.5).

One thread, early termination and empty-space skipping off (every sample on every ray is taken,
as in the thesis' measurements of time per ray-voxel intersection), 400x300, grayscale preset,
object-blocked partition, on the largest real dataset and on a synthetic 1 GiB volume
(blobs:1024, which fits in no cache). For
each brick setting: median time per sample and the max/min ratio across the 132 views, the view
dependence that bricking removes. On the synthetic volume also auto bricks without reading each
brick whole into L2 first (`--no-prefetch`: the rays fetch what they touch), and with multiresolution
(`--multires`, a documented trade of detail for speed), where far bricks are sampled from coarser
levels: fewer samples, each touching fewer bytes. Writes CSVs and a plot per dataset to
build/bench/.
"""

import argparse
import sys

from common import OUT, ROUNDS_HELP, command_text, fastest_of_rounds, largest_real_dataset, \
    median, plot, source_name, write_csv

SWEEP = {"real": ["whole", "auto", "16", "32", "64", "128"],
         "synthetic": ["whole", "auto", "auto+no-prefetch", "32", "64", "128", "256",
                       "auto+multires"]}


def main():
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--frames", type=int, default=132)
    parser.add_argument("--synthetic", default="blobs:1024")
    parser.add_argument("--skip-synthetic", action="store_true")
    parser.add_argument("--skip-real", action="store_true")
    parser.add_argument("--settings", nargs="*", help="a subset of the sweep, e.g. auto auto+multires")
    parser.add_argument("--rounds", type=int, default=1, help=ROUNDS_HELP + " (131 other "
                        "views pass between two renderings of a view: none finds its bricks "
                        "still in cache)")
    args = parser.parse_args()
    sources = [] if args.skip_real else [("real", largest_real_dataset())]
    if not args.skip_synthetic:
        sources.append(("synthetic", args.synthetic))
    for kind, source in sources:
        name = source_name(source)
        print(f"chapter 4: {name}, axisorbit {args.frames} frames, 400x300, 1 thread, ERT and "
              "skipping off" + (f", fastest of {args.rounds} rounds per view"
                                if args.rounds > 1 else ""))
        parts = {s: s.split("+") for s in SWEEP[kind] if not args.settings or s in args.settings}
        settings = {setting: ["--suite", "axisorbit", "--frames", args.frames, "--size",
                              "400x300", "--threads", 1, "--ert", 1, "--no-skip-empty",
                              "--partition", "object-blocked", "--bricks", bricks, "--tf", "grayscale",
                              *[f"--{o}" for o in options]]
                    for setting, (bricks, *options) in parts.items()}
        commands, fastest = fastest_of_rounds(args.rounds, source, settings)
        series, rows = {}, []
        for setting, (bricks, *options) in parts.items():
            frames = fastest[setting]
            ns = [f["ns_per_sample"] for f in frames]
            label = (f"{bricks} ({frames[0]['bricks']} bricks, edge {frames[0]['brick_edge']})"
                     + "".join(f", {o}" for o in options))
            series[label] = ([f["frame"] for f in frames], ns)
            for f in frames:
                rows.append({**f, "bricks": setting})
            ms = [f["ms"] for f in frames]
            print(f"  {label:44s} median {median(frames, 'ns_per_sample'):6.2f} ns/sample  "
                  f"max/min {max(ns) / min(ns):5.2f}  median frame {median(frames, 'ms'):7.1f} ms"
                  f" (max/min {max(ms) / min(ms):4.2f})")
            print(f"    {command_text(commands[setting])}")
        csv_path = OUT / f"chapter4_{name}.csv"
        write_csv(csv_path, rows, ["bricks", "frame", "ms", "samples", "ns_per_sample", "bricks",
                                   "brick_edge"])
        png = OUT / f"chapter4_{name}.png"
        plot(png, f"Time per sample over axisorbit, {name} (cf. thesis Fig. 4.5)", "ns per sample",
             series)
        print(f"  -> {csv_path.name}, {png.name} in build/bench/")
    return 0


if __name__ == "__main__":
    sys.exit(main())

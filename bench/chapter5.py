"""Chapter 5 reproduced: image-tiled versus object-blocked partitions, early termination on and
off, 1 and 2 threads, time per frame over axisorbit (Fig. 5.7) and parallel speedup (§5.4).

400x300, auto bricks, grayscale preset, on the largest real dataset. Writes a CSV and a plot of the
2-thread frame times to build/bench/.
"""

import argparse
import sys

from common import OUT, ROUNDS_HELP, command_text, fastest_of_rounds, largest_real_dataset, \
    median, plot, source_name, write_csv


def main():
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--frames", type=int, default=132)
    parser.add_argument("--rounds", type=int, default=1, help=ROUNDS_HELP)
    args = parser.parse_args()
    source = largest_real_dataset()
    name = source_name(source)
    print(f"chapter 5: {name}, axisorbit {args.frames} frames, 400x300, auto bricks"
          + (f", fastest of {args.rounds} rounds per view" if args.rounds > 1 else ""))
    settings = {(partition, "off" if ert == "1" else "on", threads):
                ["--suite", "axisorbit", "--frames", args.frames, "--size", "400x300",
                 "--threads", threads, "--ert", ert, "--partition", partition, "--tf", "grayscale"]
                for partition in ("image-tiled", "object-blocked") for ert in ("1", "0.95")
                for threads in (1, 2)}
    commands, fastest = fastest_of_rounds(args.rounds, source, settings)
    series, rows, medians = {}, [], {}
    for key, frames in fastest.items():
        partition, clipping, threads = key
        medians[key] = median(frames, "ms")
        for f in frames:
            rows.append({"partition": partition, "clipping": clipping, **f})
        if threads == 2:
            series[f"{partition}, clipping {clipping}"] = (
                [f["frame"] for f in frames], [f["ms"] for f in frames])
        print(f"  {partition:14s} clipping {clipping:3s} {threads} thread(s): median "
              f"{medians[key]:7.1f} ms/frame, {median(frames, 'ns_per_sample'):5.2f} "
              f"ns/sample, load balance {median(frames, 'load_balance'):.3f}")
        print(f"    {command_text(commands[key])}")
    print("  parallel speedup, 2 threads over 1 (median frame time):")
    for partition in ("image-tiled", "object-blocked"):
        for clipping in ("off", "on"):
            s = medians[(partition, clipping, 1)] / medians[(partition, clipping, 2)]
            print(f"    {partition:14s} clipping {clipping:3s}: {s:.2f}x")
    csv_path = OUT / f"chapter5_{name}.csv"
    write_csv(csv_path, rows, ["partition", "clipping", "threads", "frame", "ms", "samples",
                               "ns_per_sample", "load_balance"])
    png = OUT / f"chapter5_{name}.png"
    plot(png, f"Time per frame over axisorbit, 2 threads, {name} (cf. thesis Fig. 5.7)",
         "ms per frame", series)
    print(f"  -> {csv_path.name}, {png.name} in build/bench/")
    return 0


if __name__ == "__main__":
    sys.exit(main())

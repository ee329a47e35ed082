"""What each rung of the moving ladder costs, in one process and through the cluster (issue 18):
the same frame (size and dynamic-resolution level) of the same camera on the same two cores, by
`rendasunder-render --meta` with 2 threads and through `rendasunder-cluster` with 2 workers of 1
thread (`WORKERS=2`) and with 1 worker of 2 threads (`make run`'s). Each is asked for the frame
REPEAT times back to back by one client process, as a session asks (the first is not counted),
and its figure is the median; rounds alternate between the three, after warm-up, and each figure
is the median over the rounds. The cluster's is the coordinator's time (what a client waits for
less the sockets), without its JPEG encoding, which the one process's figure has not either; the
encoding is in the split. Also the cluster frame's split by stage: the slowest worker's
projection, tile exchange and composition, and the coordinator's assembly and encoding. Levels
against level 0 at 800x600 show what a reduced frame costs.

  bench/rungs.py [--rounds 7] [--repeat 4] [--dataset mricron_ch2better_t1]
"""
import argparse
import json
import statistics
import subprocess
import sys

from common import RENDER, command_text, local_cluster, real_datasets, write_csv, OUT

RUNGS = [("800x600", 0), ("800x600", 3), ("400x300", 0), ("400x300", 3), ("200x150", 3)]
SHAPES = {"2x1": (2, 1), "1x2": (1, 2)}  # workers x threads
VIEW = ["--orbit", "30", "15", "2.5", "--tf", "grayscale"]


def frames(source, size, level, repeat):
    """The frame asked for `repeat` times back to back: the command, and each one's statistics."""
    cmd = [str(RENDER), *source, *VIEW, "--size", size, "--resolution-level", str(level),
           "--out", str(OUT / "rungs.jpg"), "--stats", "--repeat", str(repeat)]
    done = subprocess.run(cmd, capture_output=True, text=True)
    if done.returncode:
        raise RuntimeError(f"{command_text(cmd)}: {done.stderr.strip()}")
    return cmd, [json.loads(line) for line in done.stdout.splitlines()]


def split(stats):
    w = stats["workers"]
    worst = lambda key: max(x[key] for x in w)
    return {"project": worst("project_ms"), "exchange": worst("exchange_ms"),
            "composite": worst("composite_ms"), "assemble": stats["assemble_ms"],
            "encode": stats["encode_ms"]}


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--rounds", type=int, default=7)
    p.add_argument("--repeat", type=int, default=4)
    p.add_argument("--dataset", default="mricron_ch2better_t1")
    a = p.parse_args()
    OUT.mkdir(parents=True, exist_ok=True)
    meta = real_datasets([a.dataset])[0]
    one = ["--meta", str(meta), "--threads", "2"]
    with local_cluster(meta, *SHAPES["2x1"]) as (_, data, url2), \
         local_cluster(meta, *SHAPES["1x2"]) as (_, _data, url1):
        remote = {"2x1": ["--coordinator", url2, "--dataset", meta.parent.name],
                  "1x2": ["--coordinator", url1, "--dataset", meta.parent.name]}
        rows, partitions = [], set()
        for size, level in RUNGS:
            for source in remote.values():
                frames(source, size, level, 3)  # warm: bricks in, costs learnt
            times = {k: [] for k in ["one", *SHAPES]}
            stages = []
            for _ in range(a.rounds):
                times["one"].append(statistics.median(
                    s["ms"] for s in frames(one, size, level, a.repeat)[1][1:]))
                for name, source in remote.items():
                    counted = frames(source, size, level, a.repeat)[1][1:]
                    times[name].append(statistics.median(s["ms"] - s["encode_ms"] for s in counted))
                    partitions.update(s["cluster_partition"] for s in counted)
                    if name == "2x1":
                        stages.extend(split(s) for s in counted)
            row = {"size": size, "level": level, **{f"{k}_ms": statistics.median(v) for k, v in times.items()}}
            row.update({f"{s}_ms": statistics.median(x[s] for x in stages) for s in stages[0]})
            rows.append(row)
    base = next(r for r in rows if r["size"] == "800x600" and r["level"] == 0)
    print(f"\nRungs of {meta.parent.name}, median of {a.rounds} rounds (ms; the cluster's frames by "
          f"{', '.join(sorted(partitions))}):")
    print("| rung | one process | cluster 2x1 | ratio | cluster 1x2 | ratio | of L0 (one / 2x1) "
          "| 2x1: project | exchange | composite | assemble | encode |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        of = (f"{r['one_ms'] / base['one_ms']:.0%} / {r['2x1_ms'] / base['2x1_ms']:.0%}"
              if r["size"] == "800x600" else "")
        print(f"| {r['size']} L{r['level']} | {r['one_ms']:.1f} | {r['2x1_ms']:.1f} | "
              f"{r['2x1_ms'] / r['one_ms']:.2f}x | {r['1x2_ms']:.1f} | {r['1x2_ms'] / r['one_ms']:.2f}x | {of} | "
              f"{r['project_ms']:.1f} | {r['exchange_ms']:.1f} | {r['composite_ms']:.1f} | "
              f"{r['assemble_ms']:.1f} | {r['encode_ms']:.1f} |")
    write_csv(OUT / "rungs.csv", rows, list(rows[0]))
    print(f"\nreproduce: bench/rungs.py --rounds {a.rounds} --repeat {a.repeat} --dataset {a.dataset}")
    print(f"one process: {command_text([str(RENDER), *one, *VIEW, '--size', 'WxH', '--resolution-level', 'L', '--repeat', str(a.repeat), '--stats'])}")


if __name__ == "__main__":
    sys.exit(main())

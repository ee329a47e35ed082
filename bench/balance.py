"""The cluster against one process over a flight of new cameras (issue 18: within 1.2x): a slow
orbit of the 35 MB MRI at 800x600, each camera rendered once by `rendasunder-render --meta` with 2
threads and through `rendasunder-cluster`'s 2 workers of 1 thread at replication 1 and 2 (its
default), in turn. Per setting: the median frame time and its ratio to one process, the
planner's estimated and the measured balance (mean / max of the work per worker), the bricks
moved and the longest wait for moved bricks. Every camera is new, so each plan comes from the
last camera's brick costs, as in a flight.

  bench/balance.py [--cameras 20] [--size 800x600] [--dataset mricron_ch2better_t1]
"""
import argparse
import json
import statistics
import subprocess
import sys

from common import OUT, RENDER, command_text, local_cluster, real_datasets

SETTINGS = {"R=1": ["--replication", "1"], "R=2": ["--replication", "2"]}


def frame(source, azimuth, size):
    cmd = [str(RENDER), *source, "--orbit", f"{azimuth:.1f}", "15", "2.5", "--tf", "grayscale",
           "--size", size, "--out", str(OUT / "balance.jpg"), "--stats"]
    done = subprocess.run(cmd, capture_output=True, text=True)
    if done.returncode:
        raise RuntimeError(f"{command_text(cmd)}: {done.stderr.strip()}")
    return json.loads(done.stdout.splitlines()[-1])


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--cameras", type=int, default=20)
    p.add_argument("--size", default="800x600")
    p.add_argument("--dataset", default="mricron_ch2better_t1")
    a = p.parse_args()
    OUT.mkdir(parents=True, exist_ok=True)
    meta = real_datasets([a.dataset])[0]
    sources = {"one process": ["--meta", str(meta), "--threads", "2"]}
    rows = {name: [] for name in [*sources, *SETTINGS]}
    with local_cluster(meta, 2, 1, SETTINGS["R=1"]) as (_, _d1, url1), \
         local_cluster(meta, 2, 1, SETTINGS["R=2"]) as (_, _d2, url2):
        sources.update({"R=1": ["--coordinator", url1, "--dataset", meta.parent.name],
                        "R=2": ["--coordinator", url2, "--dataset", meta.parent.name]})
        for source in sources.values():
            frame(source, -360 / a.cameras, a.size)  # warm: bricks read, costs learnt
        for i in range(a.cameras):
            for name, source in sources.items():
                rows[name].append(frame(source, 360 * i / a.cameras, a.size))
    one = statistics.median(s["ms"] for s in rows["one process"])
    print(f"\n{a.dataset}, {a.size}, {a.cameras} cameras of a slow orbit, medians:")
    print("| setting | frame ms | of one process | estimated balance | measured balance | bricks moved | longest wait for bricks ms |")
    print("|---|---|---|---|---|---|---|")
    for name, stats in rows.items():
        ms = statistics.median(s["ms"] for s in stats)
        med = lambda key: statistics.median(s.get(key, 1.0) for s in stats)
        wait = max((w["transfer_ms"] for s in stats for w in s.get("workers", [])), default=0)
        print(f"| {name} | {ms:.1f} | {ms / one:.2f}x | {med('estimated_balance'):.2f} | "
              f"{med('measured_balance'):.2f} | {sum(s.get('bricks_moved', 0) for s in stats)} | {wait:.0f} |")
    print(f"\nreproduce: bench/balance.py --cameras {a.cameras} --size {a.size} --dataset {a.dataset}")


if __name__ == "__main__":
    sys.exit(main())

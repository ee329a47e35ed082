"""What the viewer features of issue 19 cost, side by side on the CT head: gradient opacity off
and on (unshaded and shaded, where shading's gradient is reused), and a clip box at half the
volume, over the axisorbit suite in one process, 400x300, one thread, the bone preset. And label
maps: the frog's labels (../shared/data; without it the synthetic labels:256) with the labels
preset, against the same volume drawn as a scalar one (every id > 0 opaque white, interpolated),
by the packet kernel and by the scalar one.

With --baseline BINARY (a rendasunder-render built from the code before the features), the frame
without them is measured with that binary too: what the absent features cost.

The machine is shared, so two measures: the fastest wall time of each view (other tenants only
ever add time), and the process's CPU time per frame, which time spent waiting for a core does
not count: each setting runs once with --repeat 1 and once with --repeat 1+R, and the difference
over R x frames renderings is its CPU time per frame, without start-up and loading. The settings
run in turn within each round; each keeps its least CPU time and fastest views over the rounds.
"""

import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

import common
from common import OUT, command_text, input_args, real_datasets, write_csv

# Interiors (gradient under 8 values per mm) clear, surfaces (30 and more) kept.
GRADIENT_OPACITY = [[0, 0], [8, 0], [30, 1]]


def transfer_functions(binary: Path) -> dict[str, Path]:
    """The bone preset as JSON, without and with gradient opacity, in build/bench/."""
    presets = json.loads(subprocess.run([str(binary), "--print-presets", "8"], check=True,
                                        capture_output=True, text=True).stdout)
    OUT.mkdir(parents=True, exist_ok=True)
    files = {"off": OUT / "features_bone.json", "on": OUT / "features_bone_gradient.json"}
    files["off"].write_text(json.dumps(presets["bone"]))
    files["on"].write_text(json.dumps({**presets["bone"], "gradient_opacity": GRADIENT_OPACITY}))
    return files


# A label map drawn as a scalar volume: every id above 0 opaque white.
LABELS_AS_SCALAR = {"opacity": [[0, 0], [0.5, 0], [1, 1], [255, 1]], "color": [[0, 1, 1, 1], [255, 1, 1, 1]]}


def run(binary: Path, source, args: list) -> tuple[list, float, list]:
    """One CLI run with --stats: (its frames' statistics, its CPU seconds, the command)."""
    cmd = [str(binary), *input_args(source), *map(str, args), "--stats"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    out = proc.stdout.read()
    _, status, usage = os.wait4(proc.pid, 0)
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode != 0:
        raise SystemExit(f"failed ({proc.returncode}): {command_text(cmd)}")
    return [json.loads(line) for line in out.splitlines()], usage.ru_utime + usage.ru_stime, cmd


def main():
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--frames", type=int, default=12)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--repeat", type=int, default=4, help="R: renderings of each view in the long run")
    parser.add_argument("--render", type=Path, default=common.RENDER, help="the binary measured")
    parser.add_argument("--baseline", type=Path, help="a binary of the code before the features")
    a = parser.parse_args()
    meta = real_datasets(["invesalius_cranium_ct"])[0]
    doc = json.loads(meta.read_text())
    extent = [(n - 1) * s for n, s in zip(doc["dims"], doc.get("spacing_mm", [1, 1, 1]))]
    half = [0, 0, 0, round(extent[0] / 2, 3), round(extent[1], 3), round(extent[2], 3)]  # x to the middle
    tf = transfer_functions(a.render)
    view = ["--suite", "axisorbit", "--frames", a.frames, "--size", "400x300", "--threads", 1]
    # A baseline runs right after its counterpart: the pair meets the same neighbours.
    settings = {"gradient opacity off": (a.render, meta, ["--tf", tf["off"]])}
    if a.baseline:
        settings["before the features"] = (a.baseline, meta, ["--tf", tf["off"]])
    settings["gradient opacity on"] = (a.render, meta, ["--tf", tf["on"]])
    settings["shaded, gradient opacity off"] = (a.render, meta, ["--tf", tf["off"], "--shading"])
    if a.baseline:
        settings["shaded, before the features"] = (a.baseline, meta, ["--tf", tf["off"], "--shading"])
    settings["shaded, gradient opacity on"] = (a.render, meta, ["--tf", tf["on"], "--shading"])
    settings["clip box at half the volume"] = (a.render, meta, ["--tf", tf["off"], "--clip-box", *half])
    frog = real_datasets(["pyvista_frog_tissues_labels"])[0]
    labels = frog if frog.parent.name == "pyvista_frog_tissues_labels" else "labels:256"
    scalar = OUT / "features_labels_as_scalar.json"
    scalar.write_text(json.dumps(LABELS_AS_SCALAR))
    for shaded in ([], ["--shading"]):
        name = ", shaded" if shaded else ""
        settings[f"label map{name}"] = (a.render, labels, ["--tf", "labels", *shaded])
        settings[f"as a scalar volume{name}"] = (a.render, labels, ["--tf", scalar, *shaded])
        settings[f"as a scalar volume, scalar kernel{name}"] = (
            a.render, labels, ["--tf", scalar, "--no-packets", *shaded])
    pairs = {"unshaded": ("gradient opacity off", "before the features"),
             "shaded": ("shaded, gradient opacity off", "shaded, before the features")}
    commands, fastest = {}, {key: {} for key in settings}
    cpu = {key: [] for key in settings}  # per round
    for _ in range(a.rounds):
        for key, (binary, source, args) in settings.items():
            _, short, _ = run(binary, source, [*view, *args, "--repeat", 1])
            frames, long, commands[key] = run(binary, source, [*view, *args, "--repeat", 1 + a.repeat])
            cpu[key].append((long - short) / (a.repeat * a.frames))
            best = fastest[key]
            for f in frames:
                if f["frame"] not in best or f["ms"] < best[f["frame"]]["ms"]:
                    best[f["frame"]] = f
    print(f"features: {meta.parent.name} (bone) and {common.source_name(labels)} (labels), "
          f"axisorbit {a.frames} frames, 400x300, 1 thread; "
          f"least of {a.rounds} rounds (CPU), fastest of {a.rounds} x {1 + a.repeat} renderings per view (wall)")
    print("| setting | CPU ms per frame | CPU ns per sample | wall ms per frame (median view) "
          "| samples per frame | bricks rendered | bricks clipped |")
    print("|---|---|---|---|---|---|---|")
    rows = []
    for key, best in fastest.items():
        frames = [best[k] for k in sorted(best)]
        samples = statistics.mean(f["samples"] for f in frames)
        least = min(cpu[key])
        row = {"setting": key, "cpu_ms": least * 1e3, "cpu_ns_per_sample": least * 1e9 / samples,
               "wall_ms": statistics.median(f["ms"] for f in frames), "samples": samples,
               "bricks_rendered": statistics.median(f["bricks_rendered"] for f in frames),
               "bricks_clipped": statistics.median(f.get("bricks_clipped", 0) for f in frames)}
        rows.append(row)
        print(f"| {key} | {row['cpu_ms']:.1f} | {row['cpu_ns_per_sample']:.2f} | {row['wall_ms']:.1f} | "
              f"{samples / 1e6:.2f} M | {row['bricks_rendered']:.0f} | {row['bricks_clipped']:.0f} |")
    if a.baseline:
        for name, (new, old) in pairs.items():
            ratios = sorted(n / o for n, o in zip(cpu[new], cpu[old]))
            print(f"absent features, {name}: CPU time over the code before, per round: "
                  f"median {statistics.median(ratios):.3f}, range {ratios[0]:.3f}..{ratios[-1]:.3f}")
    write_csv(OUT / "features.csv", rows, list(rows[0]))
    print(f"reproduce: bench/features.py --frames {a.frames} --rounds {a.rounds} --repeat {a.repeat}"
          + (f" --render {a.render} --baseline {a.baseline}" if a.baseline else ""))
    for key, cmd in commands.items():
        print(f"  {key}: {command_text(cmd)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

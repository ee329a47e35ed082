"""Shared pieces of the benchmarks: finding datasets, running the renderer, writing CSVs and plots."""

import contextlib
import csv
import io
import json
import shlex
import statistics
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
RENDER = ROOT / "build" / "bin" / "rendasunder-render"
OUT = ROOT / "build" / "bench"
DATA = OUT / "data"  # brick stores the benchmarks generate, kept between runs


def largest_real_dataset():
    """The largest volume in ../shared/data, else the bundled CT head (a user's clone)."""
    shared = ROOT.parent / "shared" / "data"
    metas = sorted(shared.glob("*/meta.json")) if shared.is_dir() else []
    if metas:
        return max(metas, key=lambda m: json.loads(m.read_text())["bytes"])
    return ROOT / "data" / "invesalius_cranium_ct" / "meta.json"


def input_args(source):
    """Renderer arguments for a meta.json path or a synthetic spec such as 'blobs:1024'."""
    return ["--meta", str(source)] if isinstance(source, Path) else ["--synthetic", source]


def source_name(source):
    return source.parent.name if isinstance(source, Path) else source.replace(":", "")


def render_suite(source, *args):
    """Runs rendasunder-render with --stats; returns (command, per-frame stats)."""
    cmd = [str(RENDER), *input_args(source), *map(str, args), "--stats"]
    out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
    return cmd, [json.loads(line) for line in out.splitlines()]


ROUNDS_HELP = ("pass over the suite N times, the settings in turn within each round, and keep "
               "each view's fastest rendering: the other tenants of a shared machine only ever "
               "add time, and a slow spell hits different views in different rounds")


def fastest_of_rounds(rounds, source, settings):
    """Runs render_suite(source, *args) for each setting (key -> args), `rounds` times, the
    settings in turn within a round; returns (key -> command, key -> frames), each frame the
    fastest of its renderings."""
    commands, fastest = {}, {key: {} for key in settings}
    for _ in range(rounds):
        for key, args in settings.items():
            commands[key], frames = render_suite(source, *args)
            best = fastest[key]
            for f in frames:
                if f["frame"] not in best or f["ms"] < best[f["frame"]]["ms"]:
                    best[f["frame"]] = f
    return commands, {key: [best[k] for k in sorted(best)] for key, best in fastest.items()}


def command_text(cmd):
    return shlex.join([str(Path(c).relative_to(ROOT)) if c.startswith(str(ROOT)) else c
                       for c in cmd])


def median(frames, key):
    return statistics.median(f[key] for f in frames)


def write_csv(path, rows, fields):
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=fields, extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)


def plot(path, title, ylabel, series, xlabel="frame"):
    """Line plot of {label: (xs, ys)}; skipped with a note when matplotlib is missing."""
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print(f"  (matplotlib missing: no plot {path.name})")
        return
    fig, ax = plt.subplots(figsize=(9, 4.5))
    for label, (xs, ys) in series.items():
        ax.plot(xs, ys, label=label, linewidth=1.2)
    ax.set_title(title)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def percentile(values, q):
    """The q-th percentile (nearest rank); NaN for no values."""
    v = sorted(values)
    return v[min(len(v) - 1, int(round(q / 100 * (len(v) - 1))))] if v else float("nan")


@contextlib.contextmanager
def local_cluster(meta, workers=2, threads=1, options=()):
    """`rendasunder-cluster` over one dataset (its folder linked into a temporary data folder),
    with more of its `options` if given: yields (work folder, data folder, coordinator URL) once
    every worker has joined, and stops the cluster after."""
    sys.path.insert(0, str(ROOT / "tests" / "python"))
    from test_cluster import free_port_pair
    work = Path(tempfile.mkdtemp(prefix="rendasunder-bench-"))
    data = work / "data"
    data.mkdir()
    (data / meta.parent.name).symlink_to(meta.parent)
    port = free_port_pair()
    with open(work / "cluster.log", "w") as log:
        cluster = subprocess.Popen([str(ROOT / "build/bin/rendasunder-cluster"), "--workers", str(workers),
                                    "--threads", str(threads), "--data", str(data), "--port", str(port),
                                    *options],
                                   stdout=log, stderr=subprocess.STDOUT)
        try:
            deadline = time.time() + 30
            while (work / "cluster.log").read_text().count("worker joined") < workers:
                if cluster.poll() is not None or time.time() > deadline:
                    raise RuntimeError(f"the cluster did not start: see {work / 'cluster.log'}")
                time.sleep(0.1)
            yield work, data, f"tcp://127.0.0.1:{port}"
        finally:
            cluster.send_signal(signal.SIGTERM)
            cluster.wait(timeout=20)


def write_blobs(path, n, seed=12345, blobs=12):
    """Sum of separable Gaussian blobs, n^3 uint8, written slice by slice (bounded memory)."""
    rng = np.random.default_rng(seed)
    x = np.linspace(0, 1, n, dtype=np.float32)
    parts = []
    for _ in range(blobs):
        amp, sigma = 0.35 + 0.65 * rng.random(), 0.05 + 0.10 * rng.random()
        g = [np.exp(-0.5 * ((x - (0.2 + 0.6 * rng.random())) / sigma) ** 2).astype(np.float32)
             for _ in range(3)]
        parts.append((np.float32(amp), g))
    with open(path, "wb") as f:
        for z in range(n):
            plane = np.zeros((n, n), np.float32)
            for amp, (gx, gy, gz) in parts:
                w = amp * gz[z]
                if w >= 1e-4:
                    plane += np.outer(w * gy, gx)
            f.write(np.minimum(255, 255 * plane + 0.5).astype(np.uint8).tobytes())


def synthetic_store(name, n):
    """The brick store DATA/name of write_blobs(n), made once."""
    store = DATA / name
    if (store / "meta.json").exists():
        return store
    DATA.mkdir(parents=True, exist_ok=True)
    raw = DATA / f".{name}.raw"
    t0 = time.time()
    write_blobs(raw, n)
    t1 = time.time()
    cmd = [str(RENDER.parent / "rendasunder-ingest"), str(raw), "--out", str(store), "--dims", str(n), str(n), str(n),
           "--dtype", "uint8", "--spacing", "1", "1", "1", "--quiet"]
    subprocess.run(cmd, check=True)
    raw.unlink()
    print(f"  generated {n}^3 in {t1 - t0:.0f} s, ingested in {time.time() - t1:.0f} s: "
          f"{command_text(cmd)}")
    return store


def real_datasets(ids):
    """The meta.json of each of `ids` found in ../shared/data, in that order; with none of them
    there (a user's clone), the bundled CT head."""
    shared = ROOT.parent / "shared" / "data"
    metas = [shared / i / "meta.json" for i in ids if (shared / i / "meta.json").is_file()]
    return metas or [ROOT / "data" / "invesalius_cranium_ct" / "meta.json"]


def stretch(image, width, height):
    """The image (h x w x 3 sRGB uint8) over a width x height viewport as the client draws it:
    Catmull-Rom on the bytes, clamped at the edges (tests/python/reconstruction.py, the CPU
    reference of client-web/src/frame-plane.ts); the same size is drawn as it is."""
    if image.shape[1] == width and image.shape[0] == height:
        return image
    sys.path.insert(0, str(ROOT / "tests" / "python"))
    from reconstruction import catmull_rom
    return catmull_rom(image, width, height)


def decode_image(data):
    """A PNG or JPEG as an H x W x 3 uint8 array."""
    from PIL import Image  # Pillow, which matplotlib (bench/requirements.txt) requires
    return np.asarray(Image.open(io.BytesIO(data)).convert("RGB"))

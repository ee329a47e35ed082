"""rendasunder-ingest INPUT... --out DIR/NAME: the command line, the partial folder and its rename.

Exit status: 0 done, 2 bad input or usage (one line on stderr naming the file and the problem),
1 a failure writing the output, 130 interrupted (SIGINT or SIGTERM). Whatever stops a run
removes its partial folder DIR/.NAME.partial-<pid>.

The gateway gives the inputs on stdin (--inputs-from -: a command line holds only ~2 MB, a
series of DICOM slices can be more) and the data directory as --root.
"""
from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import signal
import sys
import time
from contextlib import contextmanager
from pathlib import Path

from . import rescale as rescaling
from .sources import RAW_DTYPES, InputError, RawOptions, open_inputs
from .store import total_steps, write_store

PROG = "rendasunder-ingest"
NAME = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.-]{0,127}$")  # the gateway's dataset id


class Interrupted(Exception):
    pass


class Progress:
    """One counter over every step (sampled slices, then each level's slabs): an in-place bar on
    a terminal, JSON lines on stdout with --progress-json, and a final line."""

    def __init__(self, total: int, quiet: bool, as_json: bool):
        self.done, self.total, self.stage = 0, total, ""
        self.bar = not quiet and sys.stderr.isatty()
        self.quiet, self.as_json = quiet, as_json
        self._last = 0.0

    def step(self, stage: str) -> None:
        self.done, self.stage = self.done + 1, stage
        if self.as_json:
            print(json.dumps({"done": self.done, "total": self.total, "stage": stage}), flush=True)
        now = time.monotonic()
        if self.bar and (now - self._last > 0.1 or self.done == self.total):
            self._last = now
            width = 30
            filled = width * self.done // max(1, self.total)
            sys.stderr.write(f"\r{stage:<10} [{'#' * filled}{' ' * (width - filled)}] "
                             f"{100 * self.done // max(1, self.total):3d}%")
            sys.stderr.flush()

    def finish(self, line: str) -> None:
        if self.bar:
            sys.stderr.write("\r\033[K")
        if not self.quiet:
            sys.stderr.write(line + "\n")


def parse(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog=PROG, description="Convert a raw, NRRD, NIfTI or DICOM volume "
                                "into a RendAsunder brick store (server/ingest/FORMAT.md).")
    p.add_argument("inputs", nargs="*", metavar="INPUT",
                   help="a raw, .nrrd/.nhdr or .nii/.nii.gz file, a DICOM folder, or DICOM slices")
    p.add_argument("--inputs-from", metavar="FILE",
                   help="more inputs, NUL-separated (as find -print0 writes them); - for stdin")
    p.add_argument("--root", metavar="DIR",
                   help="every input, and every file a DICOM folder holds, must lead inside DIR")
    p.add_argument("--out", required=True, metavar="DIR/NAME", help="the dataset folder to write")
    p.add_argument("--bits", type=int, choices=(8, 16),
                   help="stored bits: 8 where not given (with --labels: 8 if every id fits, else 16)")
    p.add_argument("--window", type=float, nargs=2, metavar=("LO", "HI"),
                   help="map source values LO..HI to 0..max (overrides DICOM window and percentiles)")
    p.add_argument("--labels", action="store_true",
                   help="a label map (segmentation): ids 0..65535 copied unchanged, coarser levels"
                        " by picking voxels, the ids present listed in meta.json")
    p.add_argument("--force", action="store_true", help="replace an existing dataset NAME")
    p.add_argument("--quiet", action="store_true", help="no progress bar and no final line")
    p.add_argument("--progress-json", action="store_true",
                   help='one line {"done", "total", "stage"} on stdout per step')
    raw = p.add_argument_group("raw input")
    raw.add_argument("--dims", type=int, nargs=3, metavar=("X", "Y", "Z"))
    raw.add_argument("--dtype", choices=RAW_DTYPES)
    raw.add_argument("--endian", choices=("little", "big"), default="little")
    raw.add_argument("--spacing", type=float, nargs=3, metavar=("SX", "SY", "SZ"), default=(1, 1, 1))
    raw.add_argument("--header-bytes", type=int, default=0, metavar="N")
    a = p.parse_args(argv)
    if a.header_bytes < 0:
        p.error("--header-bytes must be >= 0")
    if a.inputs_from is not None:
        try:
            listed = sys.stdin.buffer.read() if a.inputs_from == "-" else Path(a.inputs_from).read_bytes()
        except OSError as e:
            p.error(f"--inputs-from {a.inputs_from}: {e.strerror}")
        a.inputs += [os.fsdecode(name) for name in listed.split(b"\0") if name]
    if not a.inputs:
        p.error("no INPUT given")
    return a


def _on_signal(signum, frame):
    raise Interrupted(signal.Signals(signum).name)


@contextmanager
def signals_ignored():
    """For the renames and the clean-up: a Ctrl-C then would leave half of them done."""
    old = {sig: signal.signal(sig, signal.SIG_IGN) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)


def publish(partial: Path, final: Path, force: bool) -> None:
    """Renames the finished folder to its name; with force, the old one goes only once the new one
    is in place."""
    old = final.parent / f".{final.name}.old-{os.getpid()}"
    if final.exists() or final.is_symlink():
        if not force:
            raise InputError(f"{final}: already exists (use --force to replace it)")
        os.rename(final, old)
    os.rename(partial, final)
    if old.is_symlink() or old.is_file():
        old.unlink()
    elif old.exists():
        shutil.rmtree(old)


def run(a: argparse.Namespace) -> str:
    out = Path(a.out)
    if not NAME.match(out.name) or ".." in out.name:
        raise InputError(f"{a.out}: the dataset name '{out.name}' must be letters, digits, _ . - "
                         "and not start with '.'")
    if not out.parent.is_dir():
        raise InputError(f"{out.parent}: the output directory does not exist")
    if (out.exists() or out.is_symlink()) and not a.force:
        raise InputError(f"{out}: already exists (use --force to replace it)")
    raw = RawOptions(tuple(a.dims) if a.dims else None, a.dtype, a.endian, tuple(a.spacing),
                     a.header_bytes)
    root = None
    if a.root is not None:
        root = Path(a.root).resolve()
        if not root.is_dir():
            raise InputError(f"{a.root}: the input root is not a directory")
    if a.labels and a.window is not None:
        raise InputError("--window does not apply to --labels: label ids are copied unchanged")
    volume = open_inputs(a.inputs, raw, root)
    t0 = time.monotonic()
    if a.labels:
        progress = Progress(len(rescaling.label_slabs(volume, a.bits)) + total_steps(volume.dims),
                            a.quiet, a.progress_json)
        r = rescaling.labels(volume, a.bits, on_slab=lambda i, n: progress.step("checking"))
    else:
        sampled = 0
        if a.window is None and volume.window is None:
            sampled = len(rescaling.sample_slices(volume))
        progress = Progress(sampled + total_steps(volume.dims), a.quiet, a.progress_json)
        r = rescaling.choose(volume, a.bits or 8, a.window,
                             on_slice=lambda i, n: progress.step("sampling"))
        if r.method != "percentile":  # the sample was not needed after all (uint8 kept as is)
            progress.total -= sampled

    partial = out.parent / f".{out.name}.partial-{os.getpid()}"
    partial.mkdir()
    try:
        meta = write_store(volume, r, partial, out.name, progress.step, labels=a.labels)
        with signals_ignored():
            publish(partial, out, a.force)
    except BaseException:
        with signals_ignored():
            shutil.rmtree(partial, ignore_errors=True)
        raise
    x, y, z = volume.dims
    what = f"{len(meta['labels'])} labels" if a.labels else f"rescale {r.method}"
    line = (f"{PROG}: wrote {out}: {x}x{y}x{z} {meta['dtype']}, {len(meta['levels'])} levels, "
            f"{what}, {time.monotonic() - t0:.1f} s")
    progress.finish(line)
    return line


def main(argv: list[str] | None = None) -> int:
    a = parse(argv)
    signal.signal(signal.SIGINT, _on_signal)
    signal.signal(signal.SIGTERM, _on_signal)
    try:
        run(a)
        return 0
    except InputError as e:
        print(f"{PROG}: error: {e}", file=sys.stderr)
        return 2
    except Interrupted as e:
        print(f"{PROG}: interrupted ({e}), nothing written", file=sys.stderr)
        return 130
    except OSError as e:
        print(f"{PROG}: error: {e.filename or a.out}: {e.strerror or e}", file=sys.stderr)
        return 1


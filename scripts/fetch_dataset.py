#!/usr/bin/env python3
"""Fetch and convert the bundled default dataset (InVesalius cranium CT).

The volume comes from the Debian package ``invesalius-examples``: the
example project ``Cranium.inv3`` is a gzip'd tar holding ``main.plist``
(shape, spacing, dtype) and ``matrix.dat`` (int16 Hounsfield units, shape
Z,Y,X).  It is windowed to uint8 with

    u8 = round(clip((HU + 1024) / 4095, 0, 1) * 255)

and written X fastest as ``<out>/invesalius_cranium_ct/`` with a
``meta.json``.  Running it again when the dataset is present and valid is a
no-op.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import logging
import os
import plistlib
import shutil
import subprocess
import sys
import tarfile
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

LOG = logging.getLogger("fetch_dataset")

PROJECT_ROOT = Path(__file__).resolve().parent.parent

NAME = "invesalius_cranium_ct"
PACKAGE = "invesalius-examples"
PACKAGE_VERSION = "3.1.99998-4"
LICENSE = (
    "GPL-2 (Debian copyright 'Files: *', CTI Renato Archer / InVesalius team)"
)
PATH_IN_PACKAGE = "usr/share/doc/invesalius-examples/examples/Cranium.inv3"
EXPECTED_DIMS = (256, 256, 108)  # X, Y, Z
EXPECTED_SHA256 = (
    "a4a1580b36bb579d6417a0d78ff89c296c2a6aa56d3ae45f910d801754d9a827"
)

HU_LO = -1024.0
HU_HI = 3071.0
FORMULA = "u8 = round(clip((HU+1024)/4095,0,1)*255)"


class FetchError(Exception):
    """An expected failure, reported as one line without a traceback."""


@dataclass(frozen=True)
class VolumeInfo:
    """What the project's main.plist says about the volume."""

    shape_zyx: tuple[int, int, int]
    spacing_xyz: tuple[float, float, float]
    dtype: str
    matrix_member: str
    study_name: str | None
    modality: str | None
    orientation: int | None
    scalar_range: tuple[int, int] | None
    window_level: tuple[float, float] | None


def raw_file_name(dims_xyz: tuple[int, int, int]) -> str:
    """Return the raw file name for the given X, Y, Z dimensions."""
    x, y, z = dims_xyz
    return f"{NAME}_{x}x{y}x{z}_uint8.raw"


def window_hu_to_uint8(hu: np.ndarray) -> np.ndarray:
    """Map Hounsfield units to uint8 with the fixed 12-bit window.

    ``u8 = round(clip((HU + 1024) / 4095, 0, 1) * 255)``.  Ties cannot occur
    for integer HU (510 * x = 4095 * (2k + 1) has no integer solution), so
    the rounding mode does not matter.
    """
    scaled = (np.asarray(hu, dtype=np.float64) - HU_LO) / (HU_HI - HU_LO)
    return np.rint(np.clip(scaled, 0.0, 1.0) * 255.0).astype(np.uint8)


def _find_member(tar: tarfile.TarFile, basename: str) -> tarfile.TarInfo:
    """Return the tar member whose file name is ``basename`` (any folder)."""
    for member in tar.getmembers():
        if member.isfile() and Path(member.name).name == basename:
            return member
    raise FetchError(f"{basename} not found in the project archive")


def read_volume_info(tar: tarfile.TarFile) -> VolumeInfo:
    """Read shape, spacing and dtype of the volume from main.plist."""
    member = _find_member(tar, "main.plist")
    fileobj = tar.extractfile(member)
    if fileobj is None:
        raise FetchError(f"cannot read {member.name} from the project archive")
    try:
        plist = plistlib.load(fileobj)
    except plistlib.InvalidFileException as exc:
        raise FetchError(
            f"{member.name} is not a valid plist: {exc}"
        ) from None
    try:
        matrix = plist["matrix"]
        shape = tuple(int(v) for v in matrix["shape"])
        spacing = tuple(float(v) for v in plist["spacing"])
        dtype = str(matrix.get("dtype", "int16"))
        filename = str(matrix.get("filename", "matrix.dat"))
    except (KeyError, TypeError, ValueError) as exc:
        raise FetchError(
            f"{member.name} lacks matrix shape/spacing: {exc!r}"
        ) from None
    if len(shape) != 3 or len(spacing) != 3:
        raise FetchError(
            f"{member.name}: expected 3-D shape and spacing, "
            f"got {shape} and {spacing}"
        )
    folder = str(Path(member.name).parent)
    matrix_member = filename if folder == "." else f"{folder}/{filename}"

    def pair(key: str, cast):
        value = plist.get(key)
        return None if value is None else tuple(cast(v) for v in value)

    level = plist.get("window_level")
    width = plist.get("window_width")
    return VolumeInfo(
        shape_zyx=shape,
        spacing_xyz=spacing,
        dtype=dtype,
        matrix_member=matrix_member,
        study_name=plist.get("name"),
        modality=plist.get("modality"),
        orientation=plist.get("orientation"),
        scalar_range=pair("scalar_range", int),
        window_level=(
            None
            if level is None or width is None
            else (float(level), float(width))
        ),
    )


def read_matrix(tar: tarfile.TarFile, info: VolumeInfo) -> np.ndarray:
    """Read matrix.dat as a (Z, Y, X) array, checking its size first."""
    if info.dtype != "int16":
        raise FetchError(
            f"unexpected matrix dtype {info.dtype!r} (want int16)"
        )
    try:
        member = tar.getmember(info.matrix_member)
    except KeyError:
        raise FetchError(
            f"{info.matrix_member} not found in the project archive"
        ) from None
    dtype = np.dtype("<i2")
    expected = int(np.prod(info.shape_zyx)) * dtype.itemsize
    if member.size != expected:
        raise FetchError(
            f"size mismatch: {member.name} has {member.size} bytes, shape "
            f"{list(info.shape_zyx)} x int16 needs {expected}"
        )
    fileobj = tar.extractfile(member)
    if fileobj is None:
        raise FetchError(f"cannot read {member.name} from the project archive")
    data = fileobj.read()
    if len(data) != expected:
        raise FetchError(
            f"size mismatch: read {len(data)} bytes of {member.name}, "
            f"expected {expected}"
        )
    return np.frombuffer(data, dtype=dtype).reshape(info.shape_zyx)


def convert_project(
    inv3_path: Path,
) -> tuple[np.ndarray, VolumeInfo, tuple[int, int]]:
    """Open an .inv3 project; return the uint8 (Z, Y, X) volume, the plist
    info and the (min, max) of the original HU values."""
    try:
        with tarfile.open(inv3_path, "r:gz") as tar:
            info = read_volume_info(tar)
            hu = read_matrix(tar, info)
    except (tarfile.TarError, OSError, EOFError) as exc:
        raise FetchError(
            f"cannot read project archive {inv3_path}: {exc}"
        ) from None
    # InVesalius stores the matrix as (Z, Y, X) C-order, i.e. X fastest;
    # this is already the raw layout we want (no flips or transposes).
    return window_hu_to_uint8(hu), info, (int(hu.min()), int(hu.max()))


def build_meta(
    volume: np.ndarray,
    info: VolumeInfo,
    digest: str,
    original_range: tuple[int, int] | None = None,
) -> dict:
    """Build meta.json in the format of the shared data folder."""
    z, y, x = volume.shape
    dims = [x, y, z]
    meta = {
        "name": NAME,
        "raw_file": raw_file_name((x, y, z)),
        "dims": dims,
        "dtype": "uint8",
        "byte_order": "little-endian (single bytes)",
        "layout": "X fastest: offset = x + X*(y + Y*z); no header",
        "bytes": int(volume.size),
        "sha256": digest,
        "uint8_stats": {
            "min": int(volume.min()),
            "max": int(volume.max()),
            "mean": round(float(volume.mean()), 3),
        },
        "spacing_mm": list(info.spacing_xyz),
        "original_dtype": "int16 (Hounsfield units)",
    }
    if original_range is not None:
        meta["original_range"] = list(original_range)
    if info.scalar_range is not None:
        meta["original_scalar_range_in_project"] = list(info.scalar_range)
    code = (
        f"{info.orientation} = axial"
        if info.orientation == 1
        else (f"{info.orientation}")
    )
    meta["orientation"] = (
        "as stored by InVesalius (matrix shape Z,Y,X; project orientation "
        f"code {code})"
    )
    meta["windowing"] = {
        "method": "fixed linear HU window, clipped (12-bit HU range -> 8 bit, "
        "i.e. (HU+1024)/16)",
        "lo": HU_LO,
        "hi": HU_HI,
        "formula": FORMULA,
        "hint": "air~0, water~64, soft tissue~60-70, bone~80-200",
    }
    if info.study_name is not None:
        meta["study_name_in_project"] = info.study_name
    if info.window_level is not None:
        meta["project_window_level"] = list(info.window_level)
    meta["modality"] = "CT (human head, skull)"
    meta["source"] = {
        "manager": "apt (Debian 12 bookworm)",
        "package": PACKAGE,
        "version": PACKAGE_VERSION,
        "install_command": "apt-get download invesalius-examples && "
        "dpkg-deb -x invesalius-examples_*.deb root/",
        "path_in_package": "/" + PATH_IN_PACKAGE,
        "license": LICENSE,
        "license_source": "/usr/share/doc/invesalius-examples/copyright",
        "data_note": "InVesalius example project 'ProMED CT 0051' (human "
        "head/skull CT); volume is matrix.dat inside the gzip'd tar",
        "fetched_by": "scripts/fetch_dataset.py",
    }
    return meta


def sha256_file(path: Path) -> str:
    """Return the hex sha256 of a file."""
    digest = hashlib.sha256()
    with open(path, "rb") as fileobj:
        for block in iter(lambda: fileobj.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def dataset_is_valid(target: Path) -> bool:
    """True when target has meta.json and a raw file of the expected hash."""
    raw = target / raw_file_name(EXPECTED_DIMS)
    if not (target / "meta.json").is_file() or not raw.is_file():
        return False
    return sha256_file(raw) == EXPECTED_SHA256


def _run(cmd: list[str], cwd: Path) -> subprocess.CompletedProcess:
    LOG.debug("running %s", " ".join(cmd))
    try:
        return subprocess.run(
            cmd, cwd=cwd, capture_output=True, text=True, check=False
        )
    except FileNotFoundError:
        raise FetchError(
            f"{cmd[0]} not found (this script needs Debian's apt/dpkg)"
        ) from None


def _last_line(proc: subprocess.CompletedProcess) -> str:
    lines = [
        ln for ln in (proc.stderr + proc.stdout).splitlines() if ln.strip()
    ]
    errors = [ln for ln in lines if ln.startswith("E:")]
    return (errors or lines or ["(no output)"])[-1]


def download_package(workdir: Path) -> Path:
    """Download the .deb with apt-get into workdir and return its path."""
    spec = f"{PACKAGE}={PACKAGE_VERSION}"
    # As root, apt's sandbox user _apt cannot write to a private temp dir.
    sandbox = ["-o", "APT::Sandbox::User=root"] if os.geteuid() == 0 else []
    cmd = ["apt-get", "download", *sandbox, spec]
    proc = _run(cmd, workdir)
    if proc.returncode != 0:
        LOG.info(
            "apt-get download failed (%s); running apt-get update, retrying",
            _last_line(proc),
        )
        update = ["apt-get", "update"]
        if os.geteuid() != 0 and shutil.which("sudo"):
            update = ["sudo", *update]
        upd = _run(update, workdir)
        if upd.returncode != 0:
            LOG.warning("apt-get update failed: %s", _last_line(upd))
        proc = _run(cmd, workdir)
        if proc.returncode != 0:
            raise FetchError(
                f"package {spec} is not downloadable: {_last_line(proc)}"
            )
    debs = sorted(workdir.glob(f"{PACKAGE}_*.deb"))
    if not debs:
        raise FetchError(f"apt-get download {spec} produced no .deb file")
    return debs[0]


def extract_project(deb: Path, workdir: Path) -> Path:
    """Extract the .deb and return the path of Cranium.inv3 in it."""
    root = workdir / "root"
    proc = _run(["dpkg-deb", "-x", str(deb), str(root)], workdir)
    if proc.returncode != 0:
        raise FetchError(f"dpkg-deb -x {deb.name} failed: {_last_line(proc)}")
    inv3 = root / PATH_IN_PACKAGE
    if not inv3.is_file():
        raise FetchError(f"/{PATH_IN_PACKAGE} is missing in {deb.name}")
    return inv3


def write_dataset(
    volume: np.ndarray,
    info: VolumeInfo,
    target: Path,
    original_range: tuple[int, int] | None = None,
) -> None:
    """Write raw + meta.json into a temp dir beside target, then rename."""
    target.parent.mkdir(parents=True, exist_ok=True)
    raw_bytes = np.ascontiguousarray(volume, dtype=np.uint8).tobytes()
    digest = hashlib.sha256(raw_bytes).hexdigest()
    if digest != EXPECTED_SHA256:
        raise FetchError(
            f"converted volume has sha256 {digest}, expected "
            f"{EXPECTED_SHA256} (package contents or conversion changed)"
        )
    meta = build_meta(volume, info, digest, original_range)
    staging = Path(
        tempfile.mkdtemp(prefix=f".{target.name}.", dir=target.parent)
    )
    try:
        (staging / meta["raw_file"]).write_bytes(raw_bytes)
        with open(staging / "meta.json", "w", encoding="utf-8") as fileobj:
            json.dump(meta, fileobj, indent=2)
            fileobj.write("\n")
        staging.chmod(0o755)
        old = None
        if target.exists():
            old = target.parent / f".{target.name}.old.{os.getpid()}"
            target.rename(old)
        staging.rename(target)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise


def fetch(out_dir: Path, force: bool = False, quiet: bool = False) -> Path:
    """Make sure out_dir/NAME holds the valid dataset; return its path."""
    target = out_dir / NAME
    if not force and dataset_is_valid(target):
        LOG.log(
            logging.DEBUG if quiet else logging.INFO,
            "dataset already present: %s",
            target,
        )
        return target
    with tempfile.TemporaryDirectory(prefix="fetch_dataset.") as tmp:
        workdir = Path(tmp)
        workdir.chmod(0o755)
        LOG.info("downloading %s=%s", PACKAGE, PACKAGE_VERSION)
        deb = download_package(workdir)
        inv3 = extract_project(deb, workdir)
        LOG.info("converting %s", inv3.name)
        volume, info, hu_range = convert_project(inv3)
        if tuple(reversed(volume.shape)) != EXPECTED_DIMS:
            raise FetchError(
                f"unexpected dims {list(reversed(volume.shape))}, "
                f"expected {list(EXPECTED_DIMS)}"
            )
        write_dataset(volume, info, target, hu_range)
    LOG.info("wrote %s", target)
    return target


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--out",
        type=Path,
        default=Path("data"),
        help="output folder; relative paths are relative to the "
        "project root (default: data)",
    )
    parser.add_argument(
        "--force",
        action="store_true",
        help="fetch and convert even when the dataset is present",
    )
    parser.add_argument(
        "-q",
        "--quiet",
        action="store_true",
        help="log nothing when the dataset is already present",
    )
    parser.add_argument(
        "-v", "--verbose", action="store_true", help="debug logging"
    )
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO,
        format="fetch_dataset: %(levelname)s: %(message)s",
    )
    out_dir = args.out if args.out.is_absolute() else PROJECT_ROOT / args.out
    try:
        fetch(out_dir, force=args.force, quiet=args.quiet)
    except FetchError as exc:
        LOG.error("%s", exc)
        return 1
    except KeyboardInterrupt:
        LOG.error("interrupted")
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""rendasunder-ingest as a process (python -m ingest): every input format round trip through the
brick store of server/ingest/FORMAT.md, read back here from the chunk files by a reader of our
own; coarse levels against the filter written out longhand; bad input; an interrupted run; and
the gateway's POST /api/v1/ingestions in front of a real cluster."""
from __future__ import annotations

import hashlib
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import nibabel as nib
import nrrd
import numpy as np
import pytest
from pydicom.dataset import Dataset, FileMetaDataset
from pydicom.uid import CTImageStorage, ExplicitVRLittleEndian, generate_uid

ROOT = Path(__file__).resolve().parents[2]
ENV = {**os.environ, "PYTHONPATH": str(ROOT / "server")}
C = 32


def ingest(*args, cwd=None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "ingest", *map(str, args)], capture_output=True,
                          text=True, env=ENV, cwd=cwd, timeout=300)


def converted(*args) -> dict:
    """Runs the ingester, which must succeed; the store's meta.json."""
    r = ingest(*args)
    assert r.returncode == 0, r.stderr
    out = Path(args[list(args).index("--out") + 1])
    assert "wrote" in r.stderr
    return json.loads((out / "meta.json").read_text())


# -- a reader of the store, independent of the writer ---------------------------------------------

def read_level(store: Path, k: int) -> np.ndarray:
    """Level k as [z, y, x], from its chunks: chunk (i, j, l) at ((l*ncy + j)*ncx + i) * C^3."""
    meta = json.loads((store / "meta.json").read_text())
    level = meta["levels"][k]
    x, y, z = level["dims"]
    nc = [math.ceil(d / C) for d in (x, y, z)]
    raw = np.fromfile(store / level["file"], dtype=np.dtype(meta["dtype"]).newbyteorder("<"))
    assert raw.size == nc[0] * nc[1] * nc[2] * C**3
    out = np.zeros((nc[2] * C, nc[1] * C, nc[0] * C), raw.dtype)
    n = 0
    for l in range(nc[2]):
        for j in range(nc[1]):
            for i in range(nc[0]):
                out[l * C:(l + 1) * C, j * C:(j + 1) * C, i * C:(i + 1) * C] = \
                    raw[n:n + C**3].reshape(C, C, C)
                n += C**3
    assert not out[z:].any() and not out[:, y:].any() and not out[:, :, x:].any(), "padding not 0"
    return out[:z, :y, :x]


def read_ranges(store: Path, k: int) -> np.ndarray:
    meta = json.loads((store / "meta.json").read_text())
    x, y, z = meta["levels"][k]["dims"]
    r = np.fromfile(store / meta["levels"][k]["ranges"], dtype="<u2")
    return r.reshape(math.ceil(z / C), math.ceil(y / C), math.ceil(x / C), 2)


def expected_ranges(v: np.ndarray) -> np.ndarray:
    """Min and max over voxels [c*C, c*C + C] of each axis, clamped: written out chunk by chunk."""
    z, y, x = v.shape
    out = np.zeros((math.ceil(z / C), math.ceil(y / C), math.ceil(x / C), 2), int)
    for l in range(out.shape[0]):
        for j in range(out.shape[1]):
            for i in range(out.shape[2]):
                block = v[l * C:l * C + C + 1, j * C:j * C + C + 1, i * C:i * C + C + 1]
                out[l, j, i] = block.min(), block.max()
    return out


def filtered(v: np.ndarray) -> np.ndarray:
    """The next level by FORMAT.md: [1, 2, 1] / 4 along each axis at the even fine voxels, indices
    clamped, in float64, rounded (halves up) once at the end."""
    f = v.astype(np.float64)
    for axis in range(3):
        n = f.shape[axis]
        i = 2 * np.arange(math.ceil((n - 1) / 2) + 1)
        f = sum(w * np.take(f, np.clip(i + d, 0, n - 1), axis=axis)
                for w, d in ((0.25, -1), (0.5, 0), (0.25, 1)))
    return np.floor(f + 0.5).astype(v.dtype)


def rescaled(x: np.ndarray, lo: float, hi: float, vmax: int) -> np.ndarray:
    t = np.clip((np.asarray(x, np.float64) - lo) / (hi - lo), 0, 1) * vmax
    return np.floor(t + 0.5).astype(np.uint8 if vmax == 255 else np.uint16)


def check_store(store: Path, level0: np.ndarray) -> dict:
    """Everything FORMAT.md promises about a store whose level 0 should be `level0` ([z, y, x])."""
    meta = json.loads((store / "meta.json").read_text())
    assert meta["format"] == "rendasunder-store/1" and meta["chunk"] == C
    assert meta["name"] == store.name and "raw_file" not in meta
    assert meta["dims"] == list(level0.shape[::-1])
    assert sorted(p.name for p in store.iterdir()) == sorted(
        ["meta.json"] + [lv[f] for lv in meta["levels"] for f in ("file", "ranges")])

    dims = meta["dims"]
    want_dims = [dims]
    while max(want_dims[-1]) > 32 and len(want_dims) < 6:
        want_dims.append([math.ceil((d - 1) / 2) + 1 for d in want_dims[-1]])
    assert [lv["dims"] for lv in meta["levels"]] == want_dims

    expect = level0
    for k, lv in enumerate(meta["levels"]):
        assert lv["spacing_mm"] == pytest.approx([s * 2**k for s in meta["spacing_mm"]])
        got = read_level(store, k)
        if k:
            expect = filtered(expect)
        np.testing.assert_array_equal(got, expect, err_msg=f"level {k}")
        np.testing.assert_array_equal(read_ranges(store, k), expected_ranges(got))
        assert lv["sha256"] == hashlib.sha256((store / lv["file"]).read_bytes()).hexdigest()

    assert meta["value_max"] == int(level0.max())
    vmax = meta["value_max"]
    assert meta["histogram"]["range"] == [0, vmax + 1] and meta["histogram"]["bins"] == 256
    want, _ = np.histogram(level0, bins=256, range=(0, vmax + 1))
    assert meta["histogram"]["counts"] == want.tolist()
    return meta


# -- round trips ----------------------------------------------------------------------------------

def test_raw_uint8_is_kept_as_is(tmp_path):
    v = np.random.default_rng(1).integers(0, 250, (40, 45, 70), dtype=np.uint8)
    v[5:20, 10:30, 3:50] = 7  # some structure for the ranges
    v.tofile(tmp_path / "v.raw")
    meta = converted(tmp_path / "v.raw", "--dims", 70, 45, 40, "--dtype", "uint8",
                     "--spacing", 0.5, 0.7, 2.5, "--out", tmp_path / "v")
    check_store(tmp_path / "v", v)
    assert meta["dtype"] == "uint8" and meta["spacing_mm"] == [0.5, 0.7, 2.5]
    assert meta["rescale"]["method"] == "none" and meta["rescale"]["source_dtype"] == "uint8"
    assert meta["orientation"] == {"frame": "unknown", "axes": None, "direction": np.eye(3).tolist(),
                                   "origin_mm": [0, 0, 0]}
    assert meta["source"] == {"format": "raw", "files": [str(tmp_path / "v.raw")]}
    assert [lv["dims"] for lv in meta["levels"]] == [[70, 45, 40], [36, 23, 21], [19, 12, 11]]


def test_raw_uint16_big_endian_percentiles(tmp_path):
    rng = np.random.default_rng(2)
    v = rng.gamma(2.0, 400.0, (33, 34, 65)).astype(np.uint16)
    v.astype(">u2").tofile(tmp_path / "v.raw")
    meta = converted(tmp_path / "v.raw", "--dims", 65, 34, 33, "--dtype", "uint16", "--endian",
                     "big", "--bits", 16, "--out", tmp_path / "v16")
    r = meta["rescale"]
    lo, hi = np.percentile(v.astype(np.float64), [0.5, 99.5])  # every slice is in the sample
    assert r["method"] == "percentile" and r["source_dtype"] == "uint16"
    assert (r["lo"], r["hi"]) == pytest.approx((lo, hi))
    assert meta["dtype"] == "uint16" and "65535" in r["formula"]
    check_store(tmp_path / "v16", rescaled(v, lo, hi, 65535))


def test_raw_float32_with_header_bytes(tmp_path):
    v = np.random.default_rng(3).normal(100, 30, (20, 30, 40)).astype(np.float32)
    (tmp_path / "v.raw").write_bytes(b"H" * 123 + v.tobytes())
    meta = converted(tmp_path / "v.raw", "--dims", 40, 30, 20, "--dtype", "float32",
                     "--header-bytes", 123, "--window", 50, 150, "--out", tmp_path / "vf")
    assert meta["rescale"]["method"] == "range" and meta["rescale"]["source_dtype"] == "float32"
    assert (meta["rescale"]["lo"], meta["rescale"]["hi"]) == (50, 150)
    check_store(tmp_path / "vf", rescaled(v, 50, 150, 255))
    meta = converted(tmp_path / "v.raw", "--dims", 40, 30, 20, "--dtype", "float32",
                     "--header-bytes", 123, "--out", tmp_path / "vp")
    lo, hi = np.percentile(v.astype(np.float64), [0.5, 99.5])
    check_store(tmp_path / "vp", rescaled(v, lo, hi, 255))


def test_nrrd_keeps_spacing_and_lps_orientation(tmp_path):
    v = np.random.default_rng(4).integers(-1000, 2000, (37, 50, 41), dtype=np.int16)  # [z, y, x]
    dirs = np.array([[0.8, 0, 0], [0, 0, -0.9], [0, 2.5, 0]])  # one row per axis x, y, z
    header = {"space": "left-posterior-superior", "space directions": dirs,
              "space origin": np.array([-10.0, 20.0, 30.5]), "kinds": ["domain"] * 3,
              "encoding": "raw"}
    nrrd.write(str(tmp_path / "v.nrrd"), v.transpose(2, 1, 0), header)
    meta = converted(tmp_path / "v.nrrd", "--bits", 16, "--out", tmp_path / "n")
    assert meta["spacing_mm"] == pytest.approx([0.8, 0.9, 2.5])
    o = meta["orientation"]
    assert o["frame"] == "LPS" and o["origin_mm"] == [-10.0, 20.0, 30.5]
    np.testing.assert_allclose(o["direction"], [[1, 0, 0], [0, 0, 1], [0, -1, 0]])
    lo, hi = np.percentile(v.astype(np.float64), [0.5, 99.5])
    check_store(tmp_path / "n", rescaled(v, lo, hi, 65535))
    assert meta["source"]["format"] == "nrrd" and meta["rescale"]["source_dtype"] == "int16"
    # gzip-encoded: decoded whole by pynrrd, same store
    nrrd.write(str(tmp_path / "g.nrrd"), v.transpose(2, 1, 0), {**header, "encoding": "gzip"})
    converted(tmp_path / "g.nrrd", "--bits", 16, "--out", tmp_path / "g")
    assert (tmp_path / "g" / "level0.chunks").read_bytes() == (tmp_path / "n" / "level0.chunks").read_bytes()


@pytest.mark.parametrize("suffix", [".nii", ".nii.gz"])
def test_nifti_keeps_anisotropic_spacing_and_the_affine(tmp_path, suffix):
    v = np.random.default_rng(5).integers(0, 4000, (50, 33, 45), dtype=np.uint16)  # [x, y, z] here
    theta = math.radians(20)
    rot = np.array([[math.cos(theta), -math.sin(theta), 0], [math.sin(theta), math.cos(theta), 0],
                    [0, 0, 1]])
    affine = np.eye(4)
    affine[:3, :3] = rot @ np.diag([0.6, 0.9, 3.0])
    affine[:3, 3] = [-90, 12.5, 40]
    img = nib.Nifti1Image(v, affine)
    img.header.set_zooms((0.6, 0.9, 3.0))
    nib.save(img, tmp_path / f"v{suffix}")
    meta = converted(tmp_path / f"v{suffix}", "--bits", 16, "--out", tmp_path / "m")
    assert meta["dims"] == [50, 33, 45]
    assert meta["spacing_mm"] == pytest.approx([0.6, 0.9, 3.0])
    o = meta["orientation"]
    assert o["frame"] == "RAS" and o["origin_mm"] == pytest.approx([-90, 12.5, 40])
    np.testing.assert_allclose(o["direction"], rot, atol=1e-6)
    assert meta["rescale"]["source_dtype"] == "uint16" and meta["source"]["format"] == "nifti"
    zyx = v.transpose(2, 1, 0)
    lo, hi = np.percentile(zyx.astype(np.float64), [0.5, 99.5])
    check_store(tmp_path / "m", rescaled(zyx, lo, hi, 65535))


def write_dicom_series(folder: Path, volume: np.ndarray, *, slope=1.0, intercept=0.0,
                       window=None, spacing=(0.7, 0.8, 2.0), series=None, positions=None,
                       orientation=(1, 0, 0, 0, 1, 0), names=None) -> list[Path]:
    """One CT slice file per z of volume [z, y, x] (stored values), pydicom writing them."""
    folder.mkdir(parents=True, exist_ok=True)
    series = series or generate_uid()
    row, col = np.array(orientation[:3], float), np.array(orientation[3:], float)
    normal = np.cross(row, col)
    paths = []
    for k, plane in enumerate(volume):
        meta = FileMetaDataset()
        meta.MediaStorageSOPClassUID = CTImageStorage
        meta.MediaStorageSOPInstanceUID = generate_uid()
        meta.TransferSyntaxUID = ExplicitVRLittleEndian
        ds = Dataset()
        ds.file_meta = meta
        ds.SOPClassUID, ds.SOPInstanceUID = CTImageStorage, meta.MediaStorageSOPInstanceUID
        ds.Modality, ds.SeriesInstanceUID, ds.StudyInstanceUID = "CT", series, "1.2.3"
        ds.PatientName, ds.InstanceNumber = "Test^Ingest", k + 1
        ds.Rows, ds.Columns = plane.shape
        ds.PixelSpacing = [spacing[1], spacing[0]]  # row spacing (y), column spacing (x)
        ds.SliceThickness = spacing[2]
        ds.ImageOrientationPatient = list(orientation)
        z = positions[k] if positions is not None else k * spacing[2]
        ds.ImagePositionPatient = (np.array([-50.0, -60.0, 10.0]) + z * normal).tolist()
        ds.SamplesPerPixel, ds.PhotometricInterpretation = 1, "MONOCHROME2"
        ds.BitsAllocated, ds.BitsStored, ds.HighBit, ds.PixelRepresentation = 16, 16, 15, 1
        ds.RescaleSlope, ds.RescaleIntercept = slope, intercept
        if window:
            ds.WindowCenter, ds.WindowWidth = window
        ds.PixelData = plane.astype("<i2").tobytes()
        p = folder / (names[k] if names else f"slice{k:03d}.dcm")
        ds.save_as(p, enforce_file_format=True)
        paths.append(p)
    return paths


def test_dicom_series_shuffled_with_rescale_and_window(tmp_path):
    rng = np.random.default_rng(6)
    stored = rng.integers(0, 3000, (12, 40, 36), dtype=np.int16)  # [z, y, x]
    # file names in an order unrelated to the slice positions
    names = [f"IM{n:04d}" for n in rng.permutation(12)]
    write_dicom_series(tmp_path / "series", stored, slope=2.0, intercept=-1024.0,
                       window=(40, 400), names=names)
    meta = converted(tmp_path / "series", "--out", tmp_path / "d")
    hu = stored * 2.0 - 1024.0
    check_store(tmp_path / "d", rescaled(hu, 40 - 200, 40 + 200, 255))
    r = meta["rescale"]
    assert r["method"] == "dicom-window" and (r["lo"], r["hi"]) == (-160, 240)
    assert r["slope"] == 2.0 and r["intercept"] == -1024.0 and r["source_dtype"] == "int16"
    assert meta["dims"] == [36, 40, 12] and meta["spacing_mm"] == pytest.approx([0.7, 0.8, 2.0])
    o = meta["orientation"]
    assert o["frame"] == "LPS" and o["origin_mm"] == pytest.approx([-50, -60, 10])
    np.testing.assert_allclose(o["direction"], np.eye(3))
    assert meta["modality"] == "CT" and meta["source"]["format"] == "dicom"
    assert [Path(f).name for f in meta["source"]["files"]] == names  # ordered by position
    # the files given one by one, in yet another order; a window on the command line wins
    files = sorted((tmp_path / "series").iterdir())
    meta = converted(*files, "--window", -1024, 3000, "--out", tmp_path / "d2")
    assert meta["rescale"]["method"] == "range"
    check_store(tmp_path / "d2", rescaled(hu, -1024, 3000, 255))


def test_dicom_slices_ordered_along_an_oblique_normal(tmp_path):
    stored = np.arange(4 * 8 * 9, dtype=np.int16).reshape(4, 8, 9)
    c, s = math.cos(0.3), math.sin(0.3)
    orient = (c, s, 0, 0, 0, -1)  # +x along (c, s, 0), +y along -z: the normal is (-s, c, 0)
    write_dicom_series(tmp_path / "obl", stored, orientation=orient, positions=[3, 1, 2, 0],
                       names=["a", "b", "c", "d"])
    meta = converted(tmp_path / "obl", "--window", 0, 287, "--out", tmp_path / "o")
    check_store(tmp_path / "o", rescaled(stored[[3, 1, 2, 0]], 0, 287, 255))
    normal = np.cross(orient[:3], orient[3:])
    np.testing.assert_allclose(np.array(meta["orientation"]["direction"])[:, 2], normal, atol=1e-9)


def test_constant_volume_stays_constant_and_a_ramp_gives_the_filter(tmp_path):
    np.full((45, 40, 70), 77, np.uint8).tofile(tmp_path / "c.raw")
    meta = converted(tmp_path / "c.raw", "--dims", 70, 40, 45, "--dtype", "uint8", "--out", tmp_path / "c")
    assert len(meta["levels"]) == 3
    for k in range(len(meta["levels"])):
        level = read_level(tmp_path / "c", k)
        assert (level == 77).all() and (read_ranges(tmp_path / "c", k) == 77).all()
    # v = 4x along x: coarse i = (4(2i-1) + 8(2i) + 4(2i+1)) / 4 = 8i inside, the clamped ends
    # give (0 + 0 + 4) / 4 = 1 at i = 0 and 4 * 39 = 156 at i = 20 (fine 40 is beyond 39)
    ramp = np.broadcast_to((4 * np.arange(40)).astype(np.uint8), (3, 5, 40)).copy()
    ramp.tofile(tmp_path / "r.raw")
    meta = converted(tmp_path / "r.raw", "--dims", 40, 5, 3, "--dtype", "uint8", "--out", tmp_path / "r")
    assert [lv["dims"] for lv in meta["levels"]] == [[40, 5, 3], [21, 3, 2]]
    level1 = read_level(tmp_path / "r", 1)
    want = [1] + [8 * i for i in range(1, 20)] + [156]
    assert (level1 == np.array(want, np.uint8)).all()


def test_levels_stop_at_six(tmp_path):
    np.zeros((2, 2, 5000), np.uint8).tofile(tmp_path / "long.raw")
    meta = converted(tmp_path / "long.raw", "--dims", 5000, 2, 2, "--dtype", "uint8", "--out", tmp_path / "l")
    assert [lv["dims"] for lv in meta["levels"]] == [
        [5000, 2, 2], [2501, 2, 2], [1251, 2, 2], [626, 2, 2], [314, 2, 2], [158, 2, 2]]


def test_force_replaces_and_refuses_without_it(tmp_path):
    np.full((3, 4, 5), 1, np.uint8).tofile(tmp_path / "a.raw")
    np.full((3, 4, 5), 2, np.uint8).tofile(tmp_path / "b.raw")
    raw = ("--dims", 5, 4, 3, "--dtype", "uint8", "--out", tmp_path / "x")
    converted(tmp_path / "a.raw", *raw)
    r = ingest(tmp_path / "b.raw", *raw)
    assert r.returncode == 2 and "already exists" in r.stderr and "--force" in r.stderr
    assert (read_level(tmp_path / "x", 0) == 1).all()
    converted(tmp_path / "b.raw", *raw, "--force")
    assert (read_level(tmp_path / "x", 0) == 2).all()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.raw", "b.raw", "x"]


def test_progress_json_and_quiet(tmp_path):
    np.zeros((70, 8, 8), np.uint16).tofile(tmp_path / "p.raw")
    r = ingest(tmp_path / "p.raw", "--dims", 8, 8, 70, "--dtype", "uint16", "--progress-json",
               "--quiet", "--out", tmp_path / "p")
    assert r.returncode == 0 and r.stderr == ""
    steps = [json.loads(line) for line in r.stdout.splitlines()]
    assert [s["done"] for s in steps] == list(range(1, len(steps) + 1))
    assert all(s["total"] == len(steps) for s in steps)
    assert {s["stage"] for s in steps} == {"sampling", "level 0", "level 1", "level 2"}  # 70, 36, 19


# -- bad input --------------------------------------------------------------------------------------

def _series(tmp_path, **change):
    """A 4-slice series whose last slice differs in one way."""
    v, series = np.zeros((4, 6, 6), np.int16), generate_uid()
    write_dicom_series(tmp_path / "s", v[:3], series=series)
    last = {"series": series, "orientation": (1, 0, 0, 0, 1, 0), **change}
    write_dicom_series(tmp_path / "s", v[3:] if "rows" not in change else np.zeros((1, 7, 6), np.int16),
                       series=last["series"], positions=[3 * 2.0], orientation=last["orientation"],
                       names=["last.dcm"])
    return tmp_path / "s", "last.dcm"


def _bad_cases():
    def missing(t):
        return [t / "nothere.nii"], "nothere.nii", "no such file"

    def fifo(t):
        os.mkfifo(t / "pipe.nrrd")
        return [t / "pipe.nrrd"], "pipe.nrrd", "not a regular file"

    def unknown(t):
        (t / "notes.txt").write_text("hello")
        return [t / "notes.txt"], "notes.txt", "not a recognised format"

    def bad_nifti(t):
        (t / "junk.nii").write_bytes(b"\0" * 400)
        return [t / "junk.nii"], "junk.nii", "NIfTI"

    def bad_nifti_gz(t):
        (t / "junk.nii.gz").write_bytes(b"not gzip at all" * 30)
        return [t / "junk.nii.gz"], "junk.nii.gz", "NIfTI"

    def bad_nrrd(t):
        (t / "junk.nrrd").write_text("NRRD0004\ntype: nonsense\n\n")
        return [t / "junk.nrrd"], "junk.nrrd", "NRRD"

    def short_nrrd(t):
        nrrd.write(str(t / "short.nrrd"), np.zeros((4, 4, 4), np.uint8), {"encoding": "raw"})
        data = (t / "short.nrrd").read_bytes()
        (t / "short.nrrd").write_bytes(data[:-10])
        return [t / "short.nrrd"], "short.nrrd", "shorter"

    def complex_nifti(t):
        nib.save(nib.Nifti1Image(np.zeros((4, 4, 4), np.complex64), np.eye(4)), t / "c.nii")
        return [t / "c.nii"], "c.nii", "complex"

    def rgb_nifti(t):
        rgb = np.zeros((4, 4, 4), [("R", "u1"), ("G", "u1"), ("B", "u1")])
        nib.save(nib.Nifti1Image(rgb, np.eye(4)), t / "rgb.nii")
        return [t / "rgb.nii"], "rgb.nii", "RGB"

    def flat_nifti(t):
        nib.save(nib.Nifti1Image(np.zeros((1, 8, 8), np.int16), np.eye(4)), t / "flat.nii")
        return [t / "flat.nii"], "flat.nii", "at least 2"

    def raw_size(t):
        np.zeros(999, np.uint8).tofile(t / "v.raw")
        return [t / "v.raw", "--dims", 10, 10, 10, "--dtype", "uint8"], "v.raw", "1000"

    def raw_header(t):
        np.zeros(2000, np.uint8).tofile(t / "h.raw")
        return [t / "h.raw", "--dims", 10, 10, 10, "--dtype", "uint16", "--header-bytes", 8], "h.raw", "2008"

    def raw_dims(t):
        np.zeros(100, np.uint8).tofile(t / "d.raw")
        return [t / "d.raw", "--dims", 1, 10, 10, "--dtype", "uint8"], "d.raw", "at least 2"

    def raw_no_dtype(t):
        np.zeros(8, np.uint8).tofile(t / "n.raw")
        return [t / "n.raw", "--dims", 2, 2, 2], "n.raw", "--dtype"

    def mixed_series(t):
        folder, last = _series(t, series=generate_uid())
        return [folder], last, "SeriesInstanceUID"

    def mixed_size(t):
        folder, last = _series(t, rows=7)
        return [folder], last, "pixels"

    def mixed_orientation(t):
        folder, last = _series(t, orientation=(1, 0, 0, 0, 0, 1))
        return [folder], last, "ImageOrientationPatient"

    def missing_slices(t):
        write_dicom_series(t / "gap", np.zeros((5, 6, 6), np.int16), positions=[0, 2, 4, 10, 12])
        return [t / "gap"], "slice003.dcm", "missing slices"

    def one_slice(t):
        write_dicom_series(t / "one", np.zeros((1, 6, 6), np.int16))
        return [t / "one"], "one", "at least 2"

    def empty_dir(t):
        (t / "empty").mkdir()
        (t / "empty" / "readme.txt").write_text("no slices here")
        return [t / "empty"], "empty", "no DICOM"

    def dicom_and_junk(t):
        write_dicom_series(t / "sl", np.zeros((2, 6, 6), np.int16))
        (t / "x.txt").write_text("junk")
        return [t / "sl" / "slice000.dcm", t / "x.txt"], "x.txt", "DICOM"

    def bad_window(t):
        np.zeros(8, np.uint8).tofile(t / "w.raw")
        return [t / "w.raw", "--dims", 2, 2, 2, "--dtype", "uint8", "--window", 5, 5], "--window", "LO < HI"

    return [missing, fifo, unknown, bad_nifti, bad_nifti_gz, bad_nrrd, short_nrrd, complex_nifti,
            rgb_nifti, flat_nifti, raw_size, raw_header, raw_dims, raw_no_dtype, mixed_series,
            mixed_size, mixed_orientation, missing_slices, one_slice, empty_dir, dicom_and_junk,
            bad_window]


@pytest.mark.parametrize("case", _bad_cases(), ids=lambda f: f.__name__)
def test_bad_input_gets_one_line_naming_the_file(tmp_path, case):
    args, names, problem = case(tmp_path)
    (tmp_path / "out").mkdir()
    r = ingest(*args, "--out", tmp_path / "out" / "ds")
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    assert lines[0].startswith("rendasunder-ingest: error: ")
    assert names in lines[0] and problem in lines[0], lines[0]
    assert list((tmp_path / "out").iterdir()) == []


def test_bad_output_name(tmp_path):
    np.zeros(8, np.uint8).tofile(tmp_path / "v.raw")
    for out, problem in ((tmp_path / ".hidden", "dataset name"),
                         (tmp_path / "nodir" / "x", "does not exist")):
        r = ingest(tmp_path / "v.raw", "--dims", 2, 2, 2, "--dtype", "uint8", "--out", out)
        assert r.returncode == 2 and problem in r.stderr and len(r.stderr.splitlines()) == 1


# -- an interrupted conversion ----------------------------------------------------------------------

@pytest.mark.parametrize("stage", ["sampling", "level 0"])
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_interrupted_run_leaves_nothing(tmp_path_factory, stage, sig):
    big = tmp_path_factory.getbasetemp() / "big_float32.raw"
    if not big.exists():
        np.random.default_rng(7).standard_normal((512, 256, 256), dtype=np.float32).tofile(big)
    out = tmp_path_factory.mktemp("out")
    p = subprocess.Popen([sys.executable, "-m", "ingest", str(big), "--dims", "256", "256", "512",
                          "--dtype", "float32", "--progress-json", "--out", str(out / "big")],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV)
    for line in p.stdout:
        if json.loads(line)["stage"] == stage:
            p.send_signal(sig)
            break
    _, err = p.communicate(timeout=60)
    assert p.returncode == 130, err
    assert "interrupted" in err and "Traceback" not in err
    assert list(out.iterdir()) == []


# -- the gateway: POST /api/v1/ingestions -----------------------------------------------------------

@pytest.fixture(scope="module")
def stack(tmp_path_factory):
    from gateway_harness import cluster_and_gateway

    with cluster_and_gateway(tmp_path_factory.mktemp("ingest_gateway"), workers=1) as s:
        yield s


def wait_for(gw, location: str, timeout=60) -> dict:
    deadline = time.time() + timeout
    while time.time() < deadline:
        r = gw.get(location)
        assert r.status_code == 200, r.text
        if r.json()["state"] != "running":
            return r.json()
        time.sleep(0.1)
    raise TimeoutError(f"{location} still running")


def test_rest_ingests_a_nifti(stack):
    cluster, gw = stack
    incoming = cluster.data / "incoming"
    incoming.mkdir(exist_ok=True)
    v = np.random.default_rng(8).integers(0, 1000, (40, 36, 20), dtype=np.int16)
    nib.save(nib.Nifti1Image(v, np.diag([0.5, 0.5, 2.0, 1.0])), incoming / "brain.nii.gz")
    r = gw.post("/api/v1/ingestions", {"name": "brain", "inputs": ["incoming/brain.nii.gz"],
                                       "bits": 16})
    assert r.status_code == 202, r.text
    assert r.headers["location"] == f"/api/v1/ingestions/{r.json()['id']}"
    assert r.json()["state"] == "running" and r.json()["name"] == "brain"
    done = wait_for(gw, r.headers["location"])
    assert done["state"] == "done", done
    assert done["progress"] == 1.0 and done["done"] == done["total"] > 0
    assert done["dataset"] == "/api/v1/datasets/brain"
    listed = {d["id"]: d for d in gw.get("/api/v1/datasets").json()["datasets"]}
    assert listed["brain"]["dims"] == [40, 36, 20] and listed["brain"]["bits"] == 16
    assert listed["brain"]["spacing"] == [0.5, 0.5, 2.0]
    assert listed["brain"]["bytes"] == 40 * 36 * 20 * 2
    meta = json.loads((cluster.data / "brain" / "meta.json").read_text())
    details = gw.get("/api/v1/datasets/brain").json()
    assert details["histogram"]["counts"] == meta["histogram"]["counts"]
    assert details["value_max"] == meta["value_max"]
    assert [p.name for p in cluster.data.iterdir() if p.name.startswith(".")] == []
    assert any(i["id"] == done["id"] for i in gw.get("/api/v1/ingestions").json()["ingestions"])


def test_rest_ingests_a_label_map(stack):
    # Before: the body had no "labels", so a segmentation came in windowed to 0..255 as a scalar
    # volume (its ids 300 and 700 to other values), and "bits" was always sent as 8.
    cluster, gw = stack
    incoming = cluster.data / "incoming"
    incoming.mkdir(exist_ok=True)
    v = np.zeros((24, 20, 16), np.int16)
    v[4:12], v[12:20] = 300, 700
    nib.save(nib.Nifti1Image(v, np.eye(4)), incoming / "seg.nii.gz")
    r = gw.post("/api/v1/ingestions", {"name": "seg", "inputs": ["incoming/seg.nii.gz"], "labels": True})
    assert r.status_code == 202, r.text
    assert wait_for(gw, r.headers["location"])["state"] == "done"
    details = gw.get("/api/v1/datasets/seg").json()
    assert details["kind"] == "labels" and details["labels"] == [0, 300, 700], details
    assert details["bits"] == 16 and details["default_preset"] == "labels"
    r = gw.post("/api/v1/ingestions", {"name": "seg2", "inputs": ["incoming/seg.nii.gz"], "labels": True,
                                       "window": [0, 100]})
    assert r.status_code == 202, r.text  # the ingester refuses it, naming --window
    failed = wait_for(gw, r.headers["location"])
    assert failed["state"] == "failed" and "--window" in failed["error"], failed


def test_rest_rejects_paths_outside_the_data_directory(stack, tmp_path):
    cluster, gw = stack
    outside = tmp_path / "secret.nii"
    nib.save(nib.Nifti1Image(np.zeros((4, 4, 4), np.int16), np.eye(4)), outside)
    link = cluster.data / "sneaky.nii"
    if not link.is_symlink():
        link.symlink_to(outside)
    for given in ["../secret.nii", str(outside), "incoming/../../secret.nii", "sneaky.nii",
                  "ct/meta.json"]:  # ct is itself a symlink out of the test's data directory
        r = gw.post("/api/v1/ingestions", {"name": "leak", "inputs": [given]})
        assert r.status_code == 400, (given, r.text)
        assert r.json()["error"]["code"] == "invalid_request" and "data directory" in r.json()["error"]["message"]
    assert not (cluster.data / "leak").exists()


def test_rest_existing_name_is_a_conflict(stack):
    _, gw = stack
    r = gw.post("/api/v1/ingestions", {"name": "ct", "inputs": ["whatever.nii"]})
    assert r.status_code == 409 and r.json()["error"]["code"] == "conflict"
    r = gw.post("/api/v1/ingestions", {"name": "../x", "inputs": ["whatever.nii"]})
    assert r.status_code == 400
    r = gw.post("/api/v1/ingestions", {"name": "x", "inputs": []})
    assert r.status_code == 400 and r.json()["error"]["code"] == "invalid_request"
    assert gw.get("/api/v1/ingestions/nope").status_code == 404


def test_rest_bad_file_fails_with_the_message(stack):
    cluster, gw = stack
    (cluster.data / "incoming").mkdir(exist_ok=True)
    (cluster.data / "incoming" / "junk.nii").write_bytes(b"\0" * 100)
    r = gw.post("/api/v1/ingestions", {"name": "junk", "inputs": ["incoming/junk.nii"]})
    assert r.status_code == 202
    failed = wait_for(gw, r.headers["location"])
    assert failed["state"] == "failed"
    assert failed["error"].startswith("incoming/junk.nii: ") and "NIfTI" in failed["error"]
    r = gw.post("/api/v1/ingestions", {"name": "raw", "inputs": ["incoming/junk.nii"],
                                       "dims": [5, 5, 5], "dtype": "uint8"})
    failed = wait_for(gw, r.headers["location"])
    assert failed["state"] == "failed" and "125" in failed["error"]
    assert not (cluster.data / "junk").exists() and not (cluster.data / "raw").exists()
    assert "junk" not in {d["id"] for d in gw.get("/api/v1/datasets").json()["datasets"]}

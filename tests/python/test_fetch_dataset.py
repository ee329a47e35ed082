"""Unit tests for the pure conversion parts of scripts/fetch_dataset.py."""

from __future__ import annotations

import importlib.util
import io
import plistlib
import sys
import tarfile
from pathlib import Path

import numpy as np
import pytest

SCRIPT = Path(__file__).resolve().parents[2] / "scripts" / "fetch_dataset.py"
_spec = importlib.util.spec_from_file_location("fetch_dataset", SCRIPT)
fd = importlib.util.module_from_spec(_spec)
sys.modules["fetch_dataset"] = fd
_spec.loader.exec_module(fd)


def _add(tar: tarfile.TarFile, name: str, data: bytes) -> None:
    info = tarfile.TarInfo(name)
    info.size = len(data)
    tar.addfile(info, io.BytesIO(data))


def make_inv3(
    path: Path, shape_zyx, spacing, matrix: bytes, folder: str = "tmpabc123"
) -> Path:
    """Build a minimal InVesalius-like project tar.gz."""
    main = {
        "format_version": 1,
        "modality": "CT",
        "name": "Synthetic",
        "orientation": 1,
        "scalar_range": [-1024, 3033],
        "spacing": list(spacing),
        "window_level": -18.0,
        "window_width": 406.0,
        "matrix": {
            "dtype": "int16",
            "filename": "matrix.dat",
            "shape": list(shape_zyx),
        },
        "masks": {"0": "mask_0.plist"},
    }
    mask = {
        "mask_shape": [s + 1 for s in shape_zyx],
        "mask_file": "mask_0.dat",
    }
    with tarfile.open(path, "w:gz") as tar:
        _add(tar, f"{folder}/main.plist", plistlib.dumps(main))
        _add(tar, f"{folder}/mask_0.plist", plistlib.dumps(mask))
        _add(tar, f"{folder}/matrix.dat", matrix)
    return path


def test_window_endpoints_and_clipping():
    hu = np.array([-3000, -1025, -1024, 3071, 3072, 32767], dtype=np.int16)
    out = fd.window_hu_to_uint8(hu)
    assert out.dtype == np.uint8
    assert out.tolist() == [0, 0, 0, 255, 255, 255]


def test_window_rounding():
    # (HU + 1024) * 255 / 4095: 8 -> 0.498 (down), 9 -> 0.560 (up),
    # 24 -> 1.494 (down), 25 -> 1.557 (up), 1024 -> 63.77 (water -> 64).
    hu = np.array([-1016, -1015, -1000, -999, 0, 2047], dtype=np.int16)
    out = fd.window_hu_to_uint8(hu)
    assert out.tolist() == [0, 1, 1, 2, 64, 191]


def test_window_matches_formula_over_full_int16_range():
    hu = np.arange(-32768, 32768, dtype=np.int64).astype(np.int16)
    out = fd.window_hu_to_uint8(hu)
    expected = [
        round(min(max((int(v) + 1024) / 4095, 0.0), 1.0) * 255) for v in hu
    ]
    assert out.tolist() == expected


def test_window_keeps_shape():
    hu = np.full((2, 3, 4), -1024, dtype=np.int16)
    assert fd.window_hu_to_uint8(hu).shape == (2, 3, 4)


def test_read_volume_info_from_plist(tmp_path):
    shape = (3, 4, 5)
    matrix = np.zeros(shape, dtype="<i2").tobytes()
    inv3 = make_inv3(tmp_path / "p.inv3", shape, [0.5, 0.75, 1.5], matrix)
    with tarfile.open(inv3, "r:gz") as tar:
        info = fd.read_volume_info(tar)
    assert info.shape_zyx == shape
    assert info.spacing_xyz == (0.5, 0.75, 1.5)
    assert info.dtype == "int16"
    assert info.matrix_member == "tmpabc123/matrix.dat"
    assert info.orientation == 1
    assert info.window_level == (-18.0, 406.0)


def test_convert_project_layout_x_fastest(tmp_path):
    shape = (2, 3, 4)  # Z, Y, X
    z, y, x = np.indices(shape)
    hu = (-1024 + 16 * (x + 4 * (y + 3 * z))).astype("<i2")
    inv3 = make_inv3(tmp_path / "p.inv3", shape, [1.0, 1.0, 2.0], hu.tobytes())
    volume, info, hu_range = fd.convert_project(inv3)
    assert volume.shape == shape
    assert hu_range == (-1024, -1024 + 16 * 23)
    raw = volume.tobytes()
    # offset = x + X*(y + Y*z) must hold the value computed from that offset.
    for offset in range(len(raw)):
        assert raw[offset] == fd.window_hu_to_uint8(
            np.int16(-1024 + 16 * offset)
        )
    meta = fd.build_meta(volume, info, "0" * 64, hu_range)
    assert meta["original_range"] == [-1024, -656]
    assert meta["dims"] == [4, 3, 2]
    assert meta["bytes"] == 24
    assert meta["spacing_mm"] == [1.0, 1.0, 2.0]
    assert meta["raw_file"] == "invesalius_cranium_ct_4x3x2_uint8.raw"
    assert meta["source"]["package"] == "invesalius-examples"


def test_size_mismatch_is_reported(tmp_path):
    shape = (3, 4, 5)
    matrix = np.zeros((3, 4, 4), dtype="<i2").tobytes()  # too small
    inv3 = make_inv3(tmp_path / "p.inv3", shape, [1.0, 1.0, 1.0], matrix)
    with pytest.raises(fd.FetchError, match="size mismatch"):
        fd.convert_project(inv3)


def test_missing_main_plist_is_reported(tmp_path):
    path = tmp_path / "empty.inv3"
    with tarfile.open(path, "w:gz") as tar:
        _add(tar, "x/matrix.dat", b"\0\0")
    with pytest.raises(fd.FetchError, match="main.plist not found"):
        fd.convert_project(path)


def test_not_a_tar_is_reported(tmp_path):
    path = tmp_path / "bad.inv3"
    path.write_bytes(b"not a tar")
    with pytest.raises(fd.FetchError, match="cannot read project archive"):
        fd.convert_project(path)


def test_present_dataset_is_a_no_op(tmp_path, monkeypatch):
    target = tmp_path / fd.NAME
    target.mkdir()
    (target / "meta.json").write_text("{}")
    raw = target / fd.raw_file_name(fd.EXPECTED_DIMS)
    raw.write_bytes(b"abc")
    monkeypatch.setattr(fd, "EXPECTED_SHA256", fd.sha256_file(raw))

    def fail(*_args, **_kwargs):
        raise AssertionError("must not download")

    monkeypatch.setattr(fd, "download_package", fail)
    assert fd.fetch(tmp_path) == target

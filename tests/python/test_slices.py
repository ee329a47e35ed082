"""GET /api/v1/datasets/{id}/slice (issue 19, item 1) in this process (gateway_inprocess.py):
the voxels of known synthetic volumes come back exactly, from a raw file and from a brick store
written by the real ingester, along every axis; the spacing gives the aspect; the colour map is
a preset's over the window; bad input is a coded 4xx; the token is asked for; the gateway holds
only the plane, never the volume."""
from __future__ import annotations

import asyncio
import io
import json
import os
import threading
import tracemalloc
from pathlib import Path
from urllib.parse import quote

import numpy as np
import pytest
from PIL import Image

import fuzz
from gateway_inprocess import gateway  # puts server/ on the path, for the package below
from test_fuzz_gateway_rest import problem
from test_ingest import converted

from gateway import slices  # noqa: E402  (the package; `gateway` above is the harness's app)
from gateway.datasets import read_dataset  # noqa: E402
from gateway.errors import ApiError  # noqa: E402
from gateway.protocol import render  # noqa: E402

# Across chunk edges (32) on every axis, none a multiple of 32, and anisotropic.
DIMS, SPACING = (45, 38, 35), (0.5, 0.75, 2.0)
AXIS = {"x": 0, "y": 1, "z": 2}
TOKEN = "slices-secret"


def synthetic(dims, dtype=np.uint8, top=256, seed=19) -> np.ndarray:
    """Random voxels as (z, y, x), the raw file's order."""
    return np.random.default_rng(seed).integers(0, top, dims[::-1], dtype=np.int64).astype(dtype)


def write_raw(folder: Path, v: np.ndarray, spacing, dtype: str) -> None:
    folder.mkdir(parents=True)
    (folder / "volume.raw").write_bytes(v.astype("<u2" if dtype == "uint16" else np.uint8).tobytes())
    (folder / "meta.json").write_text(json.dumps({"raw_file": "volume.raw", "dims": list(v.shape[::-1]),
                                                  "dtype": dtype, "spacing": list(spacing)}))


def write_store(data: Path, name: str, v: np.ndarray, spacing) -> None:
    src = data.parent / f"{name}.raw"
    src.write_bytes(v.tobytes())
    converted(src, "--dims", *v.shape[::-1], "--dtype", "uint8", "--spacing", *spacing,
              "--out", data / name)


VOLUME = synthetic(DIMS)
WIDE = synthetic(DIMS, np.uint16, top=1000)


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    work = tmp_path_factory.mktemp("slices")
    data = work / "data"
    write_raw(data / "raw8", VOLUME, SPACING, "uint8")
    write_raw(data / "raw16", WIDE, SPACING, "uint16")
    write_store(data, "store8", VOLUME, SPACING)
    assert json.loads((data / "store8" / "meta.json").read_text())["chunk"] == 32
    return work


@pytest.fixture(scope="module")
def client(work):
    with gateway(work, default_dataset="raw8") as (client, _):
        yield client


def expected_plane(v: np.ndarray, axis: str, index: int) -> np.ndarray:
    """Rows down the higher in-plane axis, columns across the lower: (z, y, x) indexed."""
    at = [slice(None)] * 3
    at[2 - AXIS[axis]] = index
    return v[tuple(at)]


def decoded(r) -> np.ndarray:
    assert r.status_code == 200, r.text
    return np.asarray(Image.open(io.BytesIO(r.content)))


@pytest.mark.parametrize("dataset", ["raw8", "store8"])
@pytest.mark.parametrize("axis", ["x", "y", "z"])
def test_the_voxels_come_back_exactly(client, dataset, axis):
    n = DIMS[AXIS[axis]]
    for index in (0, 1, 31, 32, n // 2, n - 1):  # either side of a chunk edge, and the ends
        r = client.get(f"/api/v1/datasets/{dataset}/slice",
                       params={"axis": axis, "index": index, "window": "0,255"})
        got = decoded(r)
        assert r.headers["content-type"] == "image/png"
        assert got.dtype == np.uint8 and got.ndim == 2  # grey: one channel
        np.testing.assert_array_equal(got, expected_plane(VOLUME, axis, index), f"{axis}={index}")
        assert r.headers["x-slice-index"] == str(index)


@pytest.mark.parametrize("dataset", ["raw8", "store8"])
def test_spacing_gives_the_aspect(client, dataset):
    for axis, (across, down) in {"x": ("y", "z"), "y": ("x", "z"), "z": ("x", "y")}.items():
        r = client.get(f"/api/v1/datasets/{dataset}/slice", params={"axis": axis})
        h, w = decoded(r).shape
        a, d = AXIS[across], AXIS[down]
        assert (w, h) == (DIMS[a], DIMS[d])  # native resolution: a pixel a voxel
        assert r.headers["x-slice-axes"] == f"{across},{down}"
        assert [float(s) for s in r.headers["x-slice-spacing"].split(",")] == [SPACING[a], SPACING[d]]
        assert r.headers["x-slice-count"] == str(DIMS[AXIS[axis]])
        assert r.headers["x-slice-index"] == str(DIMS[AXIS[axis]] // 2)  # the middle by default


def test_a_world_position_picks_the_nearest_plane(client):
    s = SPACING[2]
    for position, index in ((0, 0), (3 * s + 0.4 * s, 3), (3 * s + 0.6 * s, 4), ((DIMS[2] - 1) * s, DIMS[2] - 1)):
        r = client.get("/api/v1/datasets/store8/slice", params={"axis": "z", "position": position})
        np.testing.assert_array_equal(decoded(r), VOLUME[index])
        assert r.headers["x-slice-position"] == f"{index * s:g}"


def test_the_window_spreads_the_colour_map(client):
    lo, hi = 60.0, 187.0  # 127 wide: no value lands half way between two bytes
    r = client.get("/api/v1/datasets/raw8/slice", params={"axis": "z", "index": 5, "window": f"{lo:g},{hi:g}"})
    want = np.clip(np.rint((VOLUME[5].astype(float) - lo) / (hi - lo) * 255), 0, 255)
    np.testing.assert_array_equal(decoded(r), want)
    assert r.headers["x-slice-window"] == "60,187"


def test_sixteen_bits_are_windowed_as_values(client):
    r = client.get("/api/v1/datasets/raw16/slice", params={"axis": "y", "index": 7, "window": "0,255"})
    np.testing.assert_array_equal(decoded(r), np.minimum(expected_plane(WIDE, "y", 7), 255))
    whole = client.get("/api/v1/datasets/raw16/slice", params={"axis": "y", "index": 7})
    assert whole.headers["x-slice-window"] == "0,65535"  # the 16-bit preset's own span
    np.testing.assert_array_equal(decoded(whole), np.rint(expected_plane(WIDE, "y", 7) / 257))


def test_a_preset_gives_its_colours(client):
    r = client.get("/api/v1/datasets/raw8/slice", params={"axis": "z", "index": 2, "tf": "hot", "window": "0,255"})
    rgb = decoded(r)
    assert rgb.shape == (DIMS[1], DIMS[0], 3)
    plane = VOLUME[2]
    # hot's ends: black at 0, white at 255; at 89.25 pure red (0.9, 0, 0).
    assert (rgb[plane == 0] == 0).all() and (rgb[plane == 255] == 255).all()
    reds = rgb[(plane >= 80) & (plane <= 89)]
    assert len(reds) and (reds[:, 1] == 0).all() and (reds[:, 0] > 150).all()


def test_the_colours_are_the_transfer_functions(client):
    """A preset placed by window and level as the browser's editor places it (tfeditor.ts: each
    colour point v at lo + v / 255 * span), sent as the span of its first and last points: every
    voxel gets the colour the 3D view's transfer function gives its value (piecewise linear,
    held at the ends)."""
    bone = client.get("/api/v1/presets/bone").json()["color"]
    window, level = 0.45, 0.4
    lo, span = (level - window / 2) * 255, window * 255
    placed = np.array([[lo + v / 255 * span, r, g, b] for v, r, g, b in bone])
    r = client.get("/api/v1/datasets/store8/slice", params={
        "axis": "y", "index": 9, "tf": "bone", "window": f"{float(placed[0, 0])!r},{float(placed[-1, 0])!r}"})
    plane = expected_plane(VOLUME, "y", 9).astype(float)
    want = np.stack([np.interp(plane, placed[:, 0], placed[:, c]) for c in (1, 2, 3)], axis=-1)
    got = decoded(r).astype(float)
    assert np.abs(got - np.rint(want * 255)).max() <= 1


def test_jpeg_is_the_same_picture_lossily(client):
    r = client.get("/api/v1/datasets/store8/slice", params={"axis": "x", "index": 20, "format": "jpeg", "quality": 95})
    assert r.headers["content-type"] == "image/jpeg"
    got = decoded(r).astype(float)
    assert np.abs(got - expected_plane(VOLUME, "x", 20)).mean() < 12  # random voxels are JPEG's worst


BAD = [
    ({"axis": "w"}, 400, "invalid_request", "axis must be x, y or z"),
    ({"axis": "X"}, 400, "invalid_request", "axis must be x, y or z"),
    ({"index": -1}, 400, "invalid_request", "index -1 is outside"),
    ({"index": DIMS[2]}, 400, "invalid_request", f"index {DIMS[2]} is outside"),
    ({"axis": "x", "index": 10**30}, 400, "invalid_request", "is outside the volume along x"),
    ({"index": "abc"}, 400, "invalid_request", "index"),
    ({"index": 1, "position": 2}, 400, "invalid_request", "not both"),
    ({"position": "nan"}, 400, "invalid_request", "outside the volume"),
    ({"position": "inf"}, 400, "invalid_request", "outside the volume"),
    ({"position": -5}, 400, "invalid_request", "outside the volume"),
    ({"position": 1e300}, 400, "invalid_request", "outside the volume"),
    ({"window": "5"}, 400, "invalid_request", "window must be LO,HI"),
    ({"window": "a,b"}, 400, "invalid_request", "window must be LO,HI"),
    ({"window": "1,2,3"}, 400, "invalid_request", "window must be LO,HI"),
    ({"window": "nan,1"}, 400, "invalid_request", "window must be LO,HI"),
    ({"window": "0,inf"}, 400, "invalid_request", "window must be LO,HI"),
    ({"window": ""}, 400, "invalid_request", "window must be LO,HI"),
    ({"window": "10,5"}, 400, "invalid_request", "LO must be below HI"),
    ({"window": "7,7"}, 400, "invalid_request", "LO must be below HI"),
    ({"format": "gif"}, 400, "invalid_request", "format must be png or jpeg"),
    ({"quality": 0}, 400, "invalid_request", "quality"),
    ({"tf": "plaid"}, 404, "not_found", "unknown transfer function preset"),
]


@pytest.mark.parametrize("params,status,code,message", BAD, ids=[json.dumps(b[0]) for b in BAD])
def test_bad_input_gets_a_coded_4xx(client, params, status, code, message):
    r = client.get("/api/v1/datasets/store8/slice", params=params)
    assert r.status_code == status, r.text
    err = r.json()["error"]
    assert err["code"] == code and message in err["message"], err


def test_an_unknown_dataset_is_404(client):
    r = client.get("/api/v1/datasets/nope/slice")
    assert r.status_code == 404 and r.json()["error"]["code"] == "unknown_dataset"


def test_a_slice_beyond_the_image_limit_is_too_large(work):
    with gateway(work, default_dataset="raw8", max_width=40, max_height=34) as (client, _):
        r = client.get("/api/v1/datasets/raw8/slice", params={"axis": "z"})  # 45 x 38 > 40 x 34
        assert r.status_code == 413 and r.json()["error"]["code"] == "too_large"
        assert client.get("/api/v1/datasets/raw8/slice", params={"axis": "x"}).status_code == 200  # 38 x 35


def test_the_token_is_asked_for(work):
    with gateway(work, default_dataset="raw8", token=TOKEN) as (client, _):
        r = client.get("/api/v1/datasets/raw8/slice")
        assert r.status_code == 401 and r.json()["error"]["code"] == "unauthorized"
        ok = client.get("/api/v1/datasets/raw8/slice", headers={"Authorization": f"Bearer {TOKEN}"})
        assert ok.status_code == 200


@pytest.mark.parametrize("layout", ["raw", "store"])
def test_only_the_plane_is_held(tmp_path, layout):
    """A volume of 8 MB, sliced across x (a raw file's worst case): the gateway's allocations stay
    within a few planes' worth."""
    dims = (200, 200, 200)
    v = synthetic(dims)
    data = tmp_path / "data"
    if layout == "raw":
        write_raw(data / "big", v, (1, 1, 1), "uint8")
    else:
        data.mkdir()
        write_store(data, "big", v, (1, 1, 1))
    ds = read_dataset(data / "big")
    voxels = slices.Slicer().voxels(ds)
    p = slices.plane(ds, "x", 77, None)
    tracemalloc.start()
    try:
        png = slices.make(voxels, ds, p, [[0, 0, 0, 0], [255, 1, 1, 1]], (0, 255), "png", 90)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    np.testing.assert_array_equal(np.asarray(Image.open(io.BytesIO(png))), v[:, :, 77])
    assert peak < v.nbytes / 8, f"{peak} bytes held for a {v.nbytes}-byte volume"


def test_slices_made_at_once_are_bounded(work, monkeypatch):
    """One slot: while a slice is being made, another is refused as overloaded (503 and
    Retry-After at the door); once it is made, the slot is free again."""
    ds = read_dataset(work / "data" / "raw8")
    slicer = slices.Slicer(at_once=1)
    p = slices.plane(ds, "z", 3, None)
    grey = [[0, 0, 0, 0], [255, 1, 1, 1]]
    gate, make = threading.Event(), slices.make
    monkeypatch.setattr(slices, "make", lambda *args: gate.wait(10) and make(*args))

    async def two():
        first = asyncio.create_task(slicer.image(ds, p, grey, (0, 255), "png", 90, 1 << 20))
        await asyncio.sleep(0.05)  # it holds the slot, its thread at the gate
        with pytest.raises(ApiError) as refused:
            await slicer.image(ds, p, grey, (0, 255), "png", 90, 1 << 20)
        gate.set()
        return refused.value, await first
    refused, png = asyncio.run(two())
    assert refused.code == render.ERROR_CODE_OVERLOADED
    again = asyncio.run(slicer.image(ds, p, grey, (0, 255), "png", 90, 1 << 20))
    for image in (png, again):
        np.testing.assert_array_equal(np.asarray(Image.open(io.BytesIO(image))), VOLUME[3])


def test_a_replaced_file_is_mapped_again(tmp_path):
    v = synthetic((8, 6, 4))
    write_raw(tmp_path / "d", v, (1, 1, 1), "uint8")
    ds = read_dataset(tmp_path / "d")
    slicer = slices.Slicer()
    np.testing.assert_array_equal(slices.raw_plane(slicer.voxels(ds), slices.Plane(2, 1)), v[1])
    new = tmp_path / "new.raw"
    new.write_bytes((255 - v).tobytes())
    os.replace(new, tmp_path / "d" / "volume.raw")  # as an ingestion replaces a dataset
    np.testing.assert_array_equal(slices.raw_plane(slicer.voxels(ds), slices.Plane(2, 1)), 255 - v[1])
    (tmp_path / "d" / "volume.raw").write_bytes(b"short")  # cut under the gateway: an error, not a crash
    with pytest.raises(ApiError) as e:
        slicer.voxels(ds)
    assert e.value.code == render.ERROR_CODE_UNAVAILABLE and "cannot read its voxels" in e.value.message


def test_mutated_queries_get_a_slice_or_a_coded_error(client):
    """fuzz.py's mutants of the queries the browser's slice views send (slice-view.ts): every
    answer is an image or a coded error, never a 500."""
    sent = ["axis=z&index=17&tf=bone&window=-12.75%2C242.25", "axis=x&index=3&tf=grayscale&window=0%2C255",
            "axis=y&position=7.5&format=jpeg&quality=80&tf=hot"]
    queries = fuzz.Mutator([q.encode() for q in sent], fuzz.seed(), max_size=1 << 12, structure="bytes")
    failures = []
    for i in range(fuzz.iterations(300)):
        query = quote(queries.mutant(i)[1], safe="&=+,;:/%?!*'()~@$")
        why = problem(client.get(f"/api/v1/datasets/store8/slice?{query}"))
        if why:
            failures.append(queries.describe(i, why))
    assert not failures, f"{len(failures)} failing cases:\n" + "\n".join(failures[:20])

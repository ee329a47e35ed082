"""GET /api/v1/datasets/{id}/gradient-histogram (issue 19, item 2) in this process
(gateway_inprocess.py): a ramp's gradient is known in world units (value per unit length, with
the spacing) on every axis, from a raw file and from a brick store; small volumes are numpy's
gradient exactly, large ones a lattice of their voxels; the gateway holds the samples, never the
volume; histograms are kept per dataset and computed a few at a time; bad ids get the error
shape."""
from __future__ import annotations

import asyncio
import os
import threading
import tracemalloc

import numpy as np
import pytest

from gateway_inprocess import gateway  # puts server/ on the path, for the package below
from test_slices import synthetic, write_raw, write_store

from gateway import gradients, slices  # noqa: E402
from gateway.datasets import read_dataset  # noqa: E402
from gateway.errors import ApiError  # noqa: E402
from gateway.protocol import render  # noqa: E402

DIMS, SPACING = (45, 38, 35), (0.5, 0.75, 2.0)  # across chunk edges, anisotropic


def ramp(dims, axis: int, rise: int) -> np.ndarray:
    """Voxels (z, y, x) rising by `rise` a voxel along `axis`."""
    index = np.indices(dims[::-1])[2 - axis]
    return (index * rise).astype(np.uint8)


def dataset(data, name, v, layout, spacing=SPACING):
    if layout == "raw":
        write_raw(data / name, v, spacing, "uint8")
    else:
        data.mkdir(exist_ok=True)
        write_store(data, name, v, spacing)
    return read_dataset(data / name)


def numpy_magnitudes(v: np.ndarray, spacing) -> np.ndarray:
    gz, gy, gx = np.gradient(v.astype(np.float64), spacing[2], spacing[1], spacing[0])
    return np.sqrt(gx**2 + gy**2 + gz**2)


@pytest.mark.parametrize("layout", ["raw", "store"])
@pytest.mark.parametrize("axis", [0, 1, 2])
def test_a_ramp_has_its_known_gradient(tmp_path, layout, axis):
    """Rising 5 a voxel along an axis of spacing s: 5 / s everywhere, faces included."""
    ds = dataset(tmp_path / "data", "ramp", ramp(DIMS, axis, 5), layout)
    h = gradients.histogram(slices.Slicer().voxels(ds), ds)
    expected = 5 / SPACING[axis]
    assert h["range"][0] == 0 and h["range"][1] == pytest.approx(expected, rel=1e-6)
    assert h["samples"] == np.prod(DIMS) and sum(h["counts"]) == h["samples"]
    assert h["counts"][-1] == h["samples"], "every sample is in the top bin, at the ramp's slope"


@pytest.mark.parametrize("layout", ["raw", "store"])
def test_a_small_volume_is_numpys_gradient(tmp_path, layout):
    v = synthetic(DIMS)
    ds = dataset(tmp_path / "data", "random", v, layout)
    m = gradients.magnitudes(slices.Slicer().voxels(ds), ds)
    np.testing.assert_allclose(m, numpy_magnitudes(v, SPACING).ravel(), rtol=1e-5)


@pytest.mark.parametrize("layout", ["raw", "store"])
def test_a_large_volume_is_a_lattice_of_its_voxels(tmp_path, layout):
    """With room for 500 samples, the same lattice every time, spread over the whole volume, each
    sample numpy's gradient at its voxel."""
    v = synthetic(DIMS)
    ds = dataset(tmp_path / "data", "random", v, layout)
    at = gradients.lattice(ds.dims, 500)
    assert np.prod([len(a) for a in at]) <= 500
    assert all(a[0] < 4 and a[-1] > n - 5 for a, n in zip(at, DIMS)), at
    assert [a.tolist() for a in at] == [a.tolist() for a in gradients.lattice(ds.dims, 500)]
    m = gradients.magnitudes(slices.Slicer().voxels(ds), ds, 500)
    full = numpy_magnitudes(v, SPACING)
    np.testing.assert_allclose(m, full[np.ix_(at[2], at[1], at[0])].ravel(), rtol=1e-5)


def test_only_the_samples_are_held(tmp_path):
    """A 128 MiB volume (a sparse file, zeros but one bright slab): the allocations stay a small
    part of it, and the slab's two faces show as gradients."""
    dims = (512, 512, 512)
    folder = tmp_path / "big"
    folder.mkdir()
    with open(folder / "volume.raw", "wb") as f:
        f.truncate(int(np.prod(dims)))
        f.seek(200 * 512 * 512)
        f.write(b"\xc8" * (100 * 512 * 512))  # z in [200, 300): 200
    (folder / "meta.json").write_text('{"raw_file": "volume.raw", "dims": [512, 512, 512]}')
    ds = read_dataset(folder)
    voxels = slices.Slicer().voxels(ds)
    tracemalloc.start()
    try:
        h = gradients.histogram(voxels, ds)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert h["samples"] <= gradients.SAMPLES
    assert peak < voxels.nbytes / 5, f"{peak} bytes held for a {voxels.nbytes}-byte volume"
    assert h["counts"][0] > 0.9 * h["samples"], "most of it is flat"


def test_histograms_are_kept_and_computed_a_few_at_a_time(tmp_path, monkeypatch):
    """One slot: while one is computed, another dataset's is refused as overloaded; once computed
    a histogram is answered again without computing; a replaced file is computed again."""
    data = tmp_path / "data"
    a = dataset(data, "a", ramp(DIMS, 0, 2), "raw")
    b = dataset(data, "b", ramp(DIMS, 1, 2), "raw")
    kept = gradients.GradientHistograms(slices.Slicer().voxels, at_once=1)
    gate, computed, compute = threading.Event(), [], gradients.histogram
    monkeypatch.setattr(gradients, "histogram",
                        lambda v, ds, n: computed.append(ds.id) or (gate.wait(10) and compute(v, ds, n)))

    async def two():
        first = asyncio.create_task(kept.get(a))
        await asyncio.sleep(0.05)  # it holds the slot, its thread at the gate
        with pytest.raises(ApiError) as refused:
            await kept.get(b)
        gate.set()
        return refused.value, await first
    refused, h = asyncio.run(two())
    assert refused.code == render.ERROR_CODE_OVERLOADED
    assert asyncio.run(kept.get(a)) is h and computed == ["a"]
    new = data / "new.raw"
    new.write_bytes(ramp(DIMS, 0, 4).tobytes())
    os.replace(new, data / "a" / "volume.raw")  # as an ingestion replaces a dataset
    again = asyncio.run(kept.get(a))
    assert computed == ["a", "a"] and again["range"][1] == pytest.approx(2 * h["range"][1])


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    work = tmp_path_factory.mktemp("gradients")
    dataset(work / "data", "ramp", ramp(DIMS, 2, 3), "raw")
    with gateway(work, default_dataset="ramp") as (client, _):
        yield client


def test_the_endpoint_answers_the_histogram(client):
    r = client.get("/api/v1/datasets/ramp/gradient-histogram")
    assert r.status_code == 200, r.text
    h = r.json()
    assert h["bins"] == gradients.BINS == len(h["counts"])
    assert h["range"] == [0, pytest.approx(3 / SPACING[2], rel=1e-6)]
    assert h["counts"][-1] == h["samples"] == np.prod(DIMS)


@pytest.mark.parametrize("dataset_id, status, code", [
    ("nope", 404, "unknown_dataset"),
    ("a..b", 400, "invalid_request"),
    ("-x", 400, "invalid_request"),
])
def test_bad_ids_get_the_error_shape(client, dataset_id, status, code):
    r = client.get(f"/api/v1/datasets/{dataset_id}/gradient-histogram")
    assert r.status_code == status, r.text
    error = r.json()["error"]
    assert error["code"] == code and dataset_id in error["message"]

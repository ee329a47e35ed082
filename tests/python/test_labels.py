"""Label maps (issue 19, item 4) in the gateway and the ingester: the label form of the JSON
transfer function at every door (REST, jobs, sessions) and its coded refusals; the dataset JSON's
kind and labels, and a label map's defaults (the labels preset, shading on); rendasunder-ingest
--labels (ids kept exactly, coarse levels picked, not filtered); slices coloured by id; and a
picture through a real cluster in which a hidden label leaves no trace."""
from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

import fuzz
from gateway_harness import Gateway, body_kwargs, rpb, spb
from gateway_inprocess import gateway, write_datasets
from test_features import next_message, until_rendered
from test_fuzz_gateway_rest import problem
from test_ingest import converted, expected_ranges, ingest, read_level, read_ranges
from test_slices import expected_plane, write_raw

FROG = Path("/work/shared/data/pyvista_frog_tissues_labels")
DIMS = (45, 38, 35)  # across chunk edges (32) on two axes
IDS = (0, 1, 2, 5, 29)
CAM = {"eye": [22, 18.5, 140], "center": [22, 18.5, 17], "up": [0, 1, 0]}
RED, GREEN = [1.0, 0.0, 0.0, 1.0], [0.0, 1.0, 0.0, 1.0]
TF = {"labels": {"1": RED, "2": GREEN}, "unit_distance": 2}


def label_volume(dims=DIMS, ids=IDS, seed=4, dtype=np.uint8) -> np.ndarray:
    """Blocks of random ids, as (z, y, x): boundaries between ids on every axis."""
    rng = np.random.default_rng(seed)
    blocks = rng.choice(np.array(ids), size=[-(-d // 4) for d in dims[::-1]])
    v = blocks.repeat(4, 0).repeat(4, 1).repeat(4, 2)
    return v[:dims[2], :dims[1], :dims[0]].astype(dtype)


def write_labels(folder: Path, v: np.ndarray, **meta) -> None:
    write_raw(folder, v, (1, 1, 1), "uint8")
    doc = json.loads((folder / "meta.json").read_text())
    (folder / "meta.json").write_text(json.dumps({**doc, **meta}))


VOLUME = label_volume()
WIDE = label_volume(ids=(0, 3, 300, 1000), dtype="<u2")


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    work = tmp_path_factory.mktemp("labels")
    data = work / "data"
    write_datasets(data)  # the in-process gateway's own "ct" and "blob"
    write_labels(data / "seg", VOLUME, kind="labels", labels=list(IDS))
    write_labels(data / "frogish", VOLUME, labels=list(IDS))  # a labels list alone, as the frog's
    write_labels(data / "badkind", VOLUME, kind="segmentation")
    write_labels(data / "badlabels", VOLUME, kind="labels", labels=[1, "2"])
    (work / "wide.raw").write_bytes(WIDE.tobytes())
    converted(work / "wide.raw", "--dims", *DIMS, "--dtype", "uint16", "--labels", "--out",
              data / "wide")
    if FROG.exists():
        (data / "frog").symlink_to(FROG)
    return work


@pytest.fixture(scope="module")
def app(work):
    with gateway(work, default_dataset="seg") as (client, cluster):
        yield client, cluster


# -- the JSON -------------------------------------------------------------------------------------

BAD = {
    "an id beyond 16 bits": ({"labels": {"65536": RED}}, "label ids must be decimal integers 0..65535"),
    "a name": ({"labels": {"skin": RED}}, "not 'skin'"),
    "a negative id": ({"labels": {"-1": RED}}, "not '-1'"),
    "a fraction": ({"labels": {"1.5": RED}}, "not '1.5'"),
    "three numbers": ({"labels": {"1": [1, 0, 0]}}, "label 1: a label's colour must be [r, g, b, a]"),
    "a string": ({"labels": {"1": [1, 0, 0, "a"]}}, "must be [r, g, b, a]"),
    "a boolean": ({"labels": {"1": [1, 0, 0, True]}}, "must be [r, g, b, a]"),
    "above one": ({"labels": {"7": [1, 0, 0, 1.5]}}, "label 7: r, g, b and a must be finite numbers within [0, 1]"),
    "below zero": ({"labels": {"7": [-0.1, 0, 0, 1]}}, "within [0, 1]"),
    "NaN": ({"labels": {"1": [float("nan"), 0, 0, 1]}}, "finite numbers"),
    "too many": ({"labels": {str(i): RED for i in range(4097)}}, "more than 4096 labels"),
    "the same id twice": ({"labels": {"1": RED, "01": GREEN}}, "label 1 is given twice"),
    "none": ({"labels": {}}, "at least one label"),
    "not an object": ({"labels": [[1, 1, 0, 0, 1]]}, "must be an object"),
    "gradient opacity": ({**TF, "gradient_opacity": [[0, 1]]}, "gradient_opacity does not apply to a label map"),
    "scalar points": ({**TF, "opacity": [[0, 1]]}, "takes no \"opacity\""),
}


@pytest.mark.parametrize("name", BAD)
def test_bad_label_maps_are_refused_by_rest_and_jobs(app, name):
    client, _ = app
    tf, words = BAD[name]
    for url, body in (("/api/v1/datasets/seg/snapshot", {"camera": CAM, "tf": tf}),
                      ("/api/v1/jobs", {"path": "axisorbit", "dataset": "seg", "tf": tf})):
        r = client.post(url, **body_kwargs(body))
        assert r.status_code == 400, r.text
        err = r.json()["error"]
        assert err["code"] == "invalid_request" and words in err["message"], err


def test_mutated_label_maps_get_a_picture_or_a_coded_error(app):
    """fuzz.py's mutants of label-map snapshot bodies: every answer is a picture or a coded
    error, never a 500."""
    client, _ = app
    sent = [{"camera": CAM, "tf": TF}, {"camera": CAM, "tf": {"labels": {"0": [0, 0, 0, 0], "65535": [1, 1, 1, 1]}},
                                        "shading": True},
            {"camera": CAM, "tf": {"labels": {"3": [0.5, 0.25, 1, 0.125]}, "opacity": [], "color": []}}]
    bodies = fuzz.Mutator([json.dumps(b).encode() for b in sent], fuzz.seed(), max_size=1 << 12, structure="json")
    failures = []
    for i in range(fuzz.iterations(300)):
        r = client.post("/api/v1/datasets/seg/snapshot", content=bodies.mutant(i)[1],
                        headers={"content-type": "application/json"})
        why = problem(r)
        if why:
            failures.append(bodies.describe(i, why))
    assert not failures, f"{len(failures)} failing cases:\n" + "\n".join(failures[:20])


def test_a_label_map_reaches_the_cluster_named_by_its_content(app):
    client, cluster = app
    r = client.post("/api/v1/datasets/seg/snapshot", json={"camera": CAM, "tf": TF})
    assert r.status_code == 200, r.text
    tf = cluster.requests[-1]["tf"]
    assert [(c.id, c.r, c.g, c.b, c.a) for c in tf.body.labels] == [(1, 1, 0, 0, 1), (2, 0, 1, 0, 1)]
    assert not tf.body.opacity and not tf.body.color and tf.body.unit_distance == 2
    # The same labels in another order and spelling: the same content, so the same name.
    client.post("/api/v1/datasets/seg/snapshot", json={"camera": CAM, "tf": {
        "labels": {"2": GREEN, "0001": RED}, "unit_distance": 2, "opacity": [], "color": []}})
    assert cluster.requests[-1]["tf"].id == tf.id
    hidden = {**TF, "labels": {**TF["labels"], "2": [0, 1, 0, 0]}}
    client.post("/api/v1/datasets/seg/snapshot", json={"camera": CAM, "tf": hidden})
    assert cluster.requests[-1]["tf"].id != tf.id


def test_a_label_map_is_shaded_with_its_preset_unless_asked_otherwise(app):
    client, cluster = app
    assert client.get("/api/v1/datasets/seg/snapshot").status_code == 200
    asked = cluster.requests[-1]
    assert asked["settings"].shading and asked["tf"].id == "preset-labels-8"
    client.post("/api/v1/datasets/seg/snapshot", json={"camera": CAM, "shading": False, "tf": "hot"})
    asked = cluster.requests[-1]
    assert not asked["settings"].shading and asked["tf"].id == "preset-hot-8"
    client.post("/api/v1/datasets/blob/snapshot", json={"camera": CAM})  # a scalar: as before
    assert not cluster.requests[-1]["settings"].shading
    assert cluster.requests[-1]["tf"].id == "preset-grayscale-8"
    r = client.post("/api/v1/jobs", json={"path": "axisorbit", "dataset": "seg", "width": 32,
                                          "height": 24, "fps": 1})
    assert r.status_code == 201, r.text
    job = client.get(f"/api/v1/jobs/{r.json()['id']}").json()
    assert job["tf"] == "labels" and job["settings"]["shading"] is True
    client.post(f"/api/v1/jobs/{job['id']}/cancel")


def test_a_session_takes_a_label_map(app):
    client, cluster = app
    preset = client.get("/api/v1/presets/labels").json()["labels"]
    with client.websocket_connect("/ws") as ws:
        ws.send_bytes(spb.ClientMessage(hello=spb.Hello(dataset="seg", width=32, height=24)).SerializeToString())
        next_message(ws, "frame")
        first = cluster.requests[-1]
        assert first["settings"].shading
        assert {str(c.id) for c in first["tf"].body.labels} == set(preset)
        body = rpb.TransferFunction()
        body.labels.add(id=1, r=1, a=1)
        body.labels.add(id=5, g=1, a=0.5)
        ws.send_bytes(spb.ClientMessage(transfer_function=spb.TransferFunctionChange(body=body)).SerializeToString())
        until_rendered(ws, cluster, lambda r: [c.id for c in r["tf"].body.labels] == [1, 5])
        ws.send_bytes(spb.ClientMessage(settings=spb.SessionSettings(shading=False)).SerializeToString())
        until_rendered(ws, cluster, lambda r: not r["settings"].shading)
        for words, change in (("label 5 is given twice", lambda b: b.labels.add(id=5, b=1, a=1)),
                              ("gradient_opacity does not apply", lambda b: b.gradient_opacity.add(factor=1)),
                              ("not '70000'", lambda b: b.labels.add(id=70000, a=1)),
                              ("within [0, 1]", lambda b: setattr(b.labels[0], "r", 2))):
            bad = rpb.TransferFunction()
            bad.CopyFrom(body)
            change(bad)
            ws.send_bytes(spb.ClientMessage(transfer_function=spb.TransferFunctionChange(body=bad)).SerializeToString())
            err = next_message(ws, "error")
            assert err.code == rpb.ERROR_CODE_INVALID_REQUEST and words in err.message, err.message


# -- the datasets ---------------------------------------------------------------------------------

def test_the_dataset_json_says_kind_and_labels(app):
    client, _ = app
    listed = {d["id"]: d for d in client.get("/api/v1/datasets").json()["datasets"]}
    for name, ids in (("seg", list(IDS)), ("frogish", list(IDS)), ("wide", [0, 3, 300, 1000])):
        d = listed[name]
        assert (d["kind"], d["labels"], d["default_preset"], d["default_shading"]) == ("labels", ids, "labels", True), name
    assert listed["wide"]["bits"] == 16
    for name in ("ct", "blob"):
        d = listed[name]
        assert d["kind"] == "scalar" and "labels" not in d and d["default_shading"] is False
    assert "badkind" not in listed and "badlabels" not in listed
    for name, words in (("badkind", "'kind' must be \"scalar\" or \"labels\""),
                        ("badlabels", "a label map's 'labels' must list its label ids")):
        r = client.get(f"/api/v1/datasets/{name}")
        assert r.status_code == 404 and words in r.json()["error"]["message"], r.text


@pytest.mark.skipif(not FROG.exists(), reason="needs ../shared/data's frog")
def test_the_frog_is_a_label_map(app):
    client, _ = app
    d = client.get("/api/v1/datasets/frog").json()
    assert d["kind"] == "labels" and d["default_preset"] == "labels" and d["default_shading"]
    meta = json.loads((FROG / "meta.json").read_text())
    assert d["labels"] == meta["labels"] and len(d["labels"]) == 26
    voxels = np.memmap(FROG / meta["raw_file"], np.uint8, mode="r", shape=tuple(meta["dims"][::-1]))
    colours = palette(client.get("/api/v1/presets/labels").json()["labels"], 8)
    r = client.get("/api/v1/datasets/frog/slice", params={"axis": "z", "index": 68, "tf": "labels"})
    np.testing.assert_array_equal(np.asarray(Image.open(io.BytesIO(r.content)).convert("RGB")),
                                  colours[voxels[68]])


# -- the ingester ---------------------------------------------------------------------------------

def test_ingest_labels_keeps_ids_and_picks_coarse_voxels(work):
    store = work / "data" / "wide"
    meta = json.loads((store / "meta.json").read_text())
    assert (meta["kind"], meta["labels"], meta["dtype"]) == ("labels", [0, 3, 300, 1000], "uint16")
    assert meta["rescale"]["formula"] == "v = x" and meta["value_max"] == 1000
    fine = read_level(store, 0)
    np.testing.assert_array_equal(fine, WIDE)
    assert len(meta["levels"]) == 2
    for k in range(1, len(meta["levels"])):
        got = read_level(store, k)
        picked = fine[np.ix_(*(np.minimum(2 * np.arange(n), m - 1) for n, m in zip(got.shape, fine.shape)))]
        np.testing.assert_array_equal(got, picked, err_msg=f"level {k}")
        assert set(np.unique(got)) <= set(meta["labels"])
        np.testing.assert_array_equal(read_ranges(store, k), expected_ranges(got))
        fine = got


def test_ingest_labels_takes_8_bits_where_the_ids_fit(tmp_path):
    (tmp_path / "v.raw").write_bytes(VOLUME.astype("<i4").tobytes())
    meta = converted(tmp_path / "v.raw", "--dims", *DIMS, "--dtype", "int32", "--labels", "--out", tmp_path / "s")
    assert (meta["dtype"], meta["labels"]) == ("uint8", list(IDS))
    np.testing.assert_array_equal(read_level(tmp_path / "s", 0), VOLUME)
    scalar = converted(tmp_path / "v.raw", "--dims", *DIMS, "--dtype", "int32", "--out", tmp_path / "t")
    assert scalar["kind"] == "scalar" and "labels" not in scalar


def one_voxel(dtype, value) -> np.ndarray:
    """VOLUME in `dtype` with voxel (x 7, y 2, z 30) set to `value`."""
    v = VOLUME.astype(dtype)
    v[30, 2, 7] = value
    return v


@pytest.mark.parametrize("values,dtype,extra,words", [
    (WIDE, "uint16", ["--bits", "8"], "label id 1000 does not fit in --bits 8"),
    (one_voxel(np.float32, 2.5), "float32", [], "voxel (7, 2, 30) is 2.5, not a label id"),
    (one_voxel("<i2", -1), "int16", [], "voxel (7, 2, 30) is -1, not a label id"),
    (one_voxel("<i4", 65536), "int32", [], "is 65536, not a label id (an integer 0..65535)"),
    (one_voxel(np.float64, np.nan), "float64", [], "voxel (7, 2, 30) is nan, not a label id"),
    (VOLUME, "uint8", ["--window", "0", "10"], "--window does not apply to --labels"),
], ids=["too wide for 8 bits", "a fraction", "negative", "beyond 16 bits", "NaN", "a window"])
def test_ingest_labels_refuses_what_is_no_label_id(tmp_path, values, dtype, extra, words):
    (tmp_path / "v.raw").write_bytes(values.tobytes())
    r = ingest(tmp_path / "v.raw", "--dims", *DIMS, "--dtype", dtype, "--labels", *extra, "--out", tmp_path / "s")
    assert r.returncode == 2 and words in r.stderr, r.stderr
    assert not list(tmp_path.glob(".s*")) and not (tmp_path / "s").exists()


# -- slices ---------------------------------------------------------------------------------------

def palette(labels: dict, bits: int) -> np.ndarray:
    """What a label map's slice shows of every id: its colour in bytes, or black."""
    out = np.zeros((1 << bits, 3), np.uint8)
    for key, (r, g, b, a) in labels.items():
        if a > 0 and int(key) < 1 << bits:
            out[int(key)] = np.rint(np.array([r, g, b]) * 255)
    return out


@pytest.mark.parametrize("dataset,volume,bits", [("seg", VOLUME, 8), ("wide", WIDE, 16)])
def test_a_label_slice_gives_the_palette_colours_exactly(app, dataset, volume, bits):
    client, _ = app
    colours = palette(client.get("/api/v1/presets/labels", params={"bits": bits}).json()["labels"], bits)
    present = [tuple(colours[i]) for i in np.unique(volume) if 0 < i < 256]
    assert len(set(present)) == len(present) and (0, 0, 0) not in present  # not passed by black
    for axis, index in (("x", 33), ("y", 0), ("z", 17)):
        r = client.get(f"/api/v1/datasets/{dataset}/slice", params={"axis": axis, "index": index, "tf": "labels"})
        assert r.status_code == 200, r.text
        got = np.asarray(Image.open(io.BytesIO(r.content)).convert("RGB"))
        np.testing.assert_array_equal(got, colours[expected_plane(volume, axis, index)])
        assert "x-slice-window" not in r.headers
        # A window means nothing to a label map, but a bad one is still refused.
        same = client.get(f"/api/v1/datasets/{dataset}/slice", params={"axis": axis, "index": index, "tf": "labels", "window": "10,20"})
        assert same.content == r.content
    bad = client.get(f"/api/v1/datasets/{dataset}/slice", params={"tf": "labels", "window": "9,1"})
    assert bad.status_code == 400 and "LO must be below HI" in bad.json()["error"]["message"]


# -- a picture through a real cluster --------------------------------------------------------------

def two_labels() -> np.ndarray:
    """Two boxes side by side along x, touching: id 1 at x 6..21, id 2 at x 22..37."""
    v = np.zeros((36, 38, 45), np.uint8)
    v[8:28, 9:29, 6:22] = 1
    v[8:28, 9:29, 22:38] = 2
    return v


def test_a_hidden_label_leaves_no_trace_in_the_picture(tmp_path):
    from test_cluster import Cluster
    from test_gateway import png_pixels
    write_labels(tmp_path / "data" / "two", two_labels(), kind="labels", labels=[0, 1, 2])
    cluster = Cluster(tmp_path, workers=2)
    gw = Gateway(tmp_path, cluster.url, cluster.data, dataset="two")
    try:
        def picture(labels: dict) -> np.ndarray:
            r = gw.post("/api/v1/datasets/two/snapshot", json={  # shaded: a label map's default
                "camera": {**CAM, "eye": [110, 70, 120]}, "width": 96, "height": 80, "format": "png",
                "tf": {"labels": labels}})
            assert r.status_code == 200, r.text
            w, h, rgb = png_pixels(r.content)
            return np.frombuffer(rgb, np.uint8).reshape(h, w, 3).astype(int)
        def tinted(rgb: np.ndarray, c: int) -> int:
            """Pixels of channel c's hue: above both others (white highlights lift all three)."""
            others = np.delete(rgb, c, axis=-1).max(axis=-1)
            return int((rgb[..., c] > others + 1).sum())
        both = picture({"1": RED, "2": GREEN})
        assert tinted(both, 0) > 200 and tinted(both, 1) > 200  # both boxes seen
        hidden = picture({"1": RED, "2": [0, 1, 0, 0]})
        assert tinted(hidden, 0) > 200, "the red box is gone"
        assert tinted(hidden, 1) == 0 and tinted(hidden, 2) == 0, "green (or a blend) shows"
    finally:
        gw.stop()
        cluster.stop()

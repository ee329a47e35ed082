"""Links to a view: POST /api/v1/views keeps a view's state under a short id, GET gives it back
(in this process, with a fake cluster: gateway_inprocess.py). Every bad id, malformed or
oversized view gets the project's error shape."""
from __future__ import annotations

import json
import sqlite3
import sys

import pytest

from gateway_harness import ROOT
from gateway_inprocess import gateway

sys.path.insert(0, str(ROOT / "server"))
from gateway.store import Store  # noqa: E402
from gateway.views import MAX_VIEW_BYTES  # noqa: E402

CAMERA = {"eye": [30, 20, 40], "center": [5, 5, 5], "up": [0, 0, 1], "fov": 30}
VIEW = {"v": 1, "dataset": "ct", "camera": CAMERA, "shading": True, "mode": "mip",
        "tf": {"preset": "bone", "window": 0.8, "level": 0.4,
               "opacity": [[i * 0.06, (i % 7) / 7] for i in range(4096)]},
        "clip": {"normal": [0, 0, -1], "depth": -0.25}, "layout": "1+3"}


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    with gateway(tmp_path_factory.mktemp("views")) as (client, _):
        yield client


def test_a_view_is_kept_under_a_short_id(client):
    r = client.post("/api/v1/views", json=VIEW)
    assert r.status_code == 201, r.text
    vid = r.json()["id"]
    assert len(vid) == 16
    got = client.get(f"/api/v1/views/{vid}")
    assert got.status_code == 200 and got.json() == VIEW
    # The same view is the same id (a digest of it), whatever the order of its keys.
    again = client.post("/api/v1/views", content=json.dumps(dict(reversed(VIEW.items()))),
                        headers={"content-type": "application/json"})
    assert again.json()["id"] == vid
    other = client.post("/api/v1/views", json={**VIEW, "shading": False}).json()["id"]
    assert other != vid
    # Only the camera and the dataset are needed; the rest takes its defaults.
    small = client.post("/api/v1/views", json={"dataset": "ct", "camera": CAMERA}).json()["id"]
    assert client.get(f"/api/v1/views/{small}").json() == {
        "v": 1, "dataset": "ct", "camera": CAMERA, "shading": False, "mode": "composite"}


def test_a_view_with_a_gradient_curve_and_a_clip_box_is_kept(client):
    # Both curves at the core's 4096 points: a body beyond 128 KB, within MAX_VIEW_BYTES.
    gradient = [[round(i * 0.0734, 4), round((i * 37 % 1000) / 1000, 3)] for i in range(4096)]
    view = {**VIEW, "tf": {**VIEW["tf"], "gradient_opacity": gradient},
            "clip_box": {"min": [10.5, 0, 20.25], "max": [200, 150.125, 160]}}
    body = json.dumps(view)
    assert 128 << 10 < len(body) <= MAX_VIEW_BYTES
    r = client.post("/api/v1/views", content=body, headers={"content-type": "application/json"})
    assert r.status_code == 201, r.text
    got = client.get(f"/api/v1/views/{r.json()['id']}").json()
    assert got == view
    # Without them it is another view: gradient opacity off, no clip box.
    assert client.post("/api/v1/views", json=VIEW).json()["id"] != r.json()["id"]


def test_a_view_with_a_label_map_is_kept(client):
    # Before: "labels: extra inputs", so a long link of a label map's view was refused.
    view = {**VIEW, "labels": {str(i): [i % 2, 0.5, 0.25, 0 if i % 3 else 1] for i in range(300)}}
    r = client.post("/api/v1/views", json=view)
    assert r.status_code == 201, r.text
    assert client.get(f"/api/v1/views/{r.json()['id']}").json() == view


def bad(**changes):
    return {**VIEW, **changes}


def gradient(points):
    return bad(tf={**VIEW["tf"], "gradient_opacity": points})


BAD_VIEWS = [
    ("unknown key", bad(colour="red"), "colour"),
    ("NaN in the camera", bad(camera={**CAMERA, "eye": [float("nan"), 0, 0]}), "camera.eye"),
    ("infinity as text", "{\"dataset\": \"ct\", \"camera\": {\"eye\": [Infinity, 0, 0], "
                         "\"center\": [0, 0, 0], \"up\": [0, 0, 1]}}", "camera.eye"),
    ("beyond a 32-bit float", bad(camera={**CAMERA, "fov": 1e39}), "camera.fov"),
    ("a string for a number", bad(camera={**CAMERA, "fov": "30"}), "camera.fov"),
    ("eye at the centre", bad(camera={**CAMERA, "eye": CAMERA["center"]}), "coincide"),
    ("fov of 190", bad(camera={**CAMERA, "fov": 190}), "field of view"),
    ("a dataset path", bad(dataset="../etc"), "not a valid id"),
    ("a preset with a slash", bad(tf={**VIEW["tf"], "preset": "a/b"}), "tf.preset"),
    ("alpha above 1", bad(tf={**VIEW["tf"], "opacity": [[0, 0], [1, 2]]}), "alphas"),
    ("a curve out of order", bad(tf={**VIEW["tf"], "opacity": [[5, 0], [1, 1]]}), "decrease"),
    ("window of 0", bad(tf={**VIEW["tf"], "window": 0}), "tf.window"),
    ("more points than the core takes",
     bad(tf={**VIEW["tf"], "opacity": [[i, 0] for i in range(4097)]}), "tf.opacity"),
    ("a zero clip normal", bad(clip={"normal": [0, 0, 0], "depth": 0}), "clip.normal"),
    ("clip depth beyond the volume", bad(clip={"normal": [0, 0, 1], "depth": 3}), "clip.depth"),
    ("a negative gradient magnitude", gradient([[-1, 0], [5, 1]]), "magnitudes must not be negative"),
    ("a gradient factor above 1", gradient([[0, 0], [5, 1.5]]), "factors must be within [0, 1]"),
    ("a negative gradient factor", gradient([[0, -0.1], [5, 1]]), "factors must be within [0, 1]"),
    ("gradient magnitudes out of order", gradient([[5, 0], [1, 1]]), "magnitudes must not decrease"),
    ("NaN in the gradient curve", gradient([[0, float("nan")]]),
     "tf.gradient_opacity.0.1: input should be a finite"),
    ("infinity in the gradient curve", gradient([[float("inf"), 1]]),
     "tf.gradient_opacity.0.0: input should be a finite"),
    ("an empty gradient curve", gradient([]), "tf.gradient_opacity: list should have at least 1"),
    ("more gradient points than the core takes", gradient([[i, 0] for i in range(4097)]),
     "tf.gradient_opacity: list should have at most 4096"),
    ("a gradient point of three numbers", gradient([[0, 0, 1]]),
     "tf.gradient_opacity.0: tuple should have at most 2"),
    ("a string for a gradient factor", gradient([[0, "1"]]),
     "tf.gradient_opacity.0.1: input should be a valid number"),
    ("a gradient curve as an object", gradient({"0": 1}),
     "tf.gradient_opacity: input should be a valid array"),
    ("a clip box inside out", bad(clip_box={"min": [5, 0, 0], "max": [1, 1, 1]}), "clip_box"),
    ("NaN in the clip box", bad(clip_box={"min": [0, 0, float("nan")], "max": [1, 1, 1]}),
     "clip_box.min.2: input should be a finite"),
    ("beyond a 32-bit float in the clip box", bad(clip_box={"min": [0, 0, 0], "max": [1, 1, 1e39]}),
     "clip_box.max.2: value error"),
    ("a clip box corner of two numbers", bad(clip_box={"min": [0, 0], "max": [1, 1, 1]}), "clip_box.min"),
    ("a clip box without max", bad(clip_box={"min": [0, 0, 0]}), "clip_box.max: field required"),
    ("an unknown key in the clip box", bad(clip_box={"min": [0, 0, 0], "max": [1, 1, 1], "mid": 0}),
     "clip_box.mid: extra inputs"),
    ("a clip box as a list", bad(clip_box=[[0, 0, 0], [1, 1, 1]]), "clip_box: input should be an object"),
    ("a label id past 65535", bad(labels={"65536": [1, 0, 0, 1]}), "not a label id"),
    ("a label id with a leading zero", bad(labels={"01": [1, 0, 0, 1]}), "not a label id"),
    ("a label id that is not a number", bad(labels={"skin": [1, 0, 0, 1]}), "labels.skin"),
    ("a label colour above 1", bad(labels={"3": [1, 0, 2, 1]}), "within [0, 1]"),
    ("a label of three numbers", bad(labels={"3": [1, 0, 0]}), "labels.3"),
    ("NaN in a label", bad(labels={"3": [1, 0, 0, float("nan")]}), "labels.3.3"),
    ("more labels than the core takes", bad(labels={str(i): [1, 1, 1, 1] for i in range(4097)}),
     "labels: dictionary should have at most 4096"),
    ("an unknown mode", bad(mode="xray"), "mode"),
    ("a future version", bad(v=2), "v"),
    ("no camera", {"dataset": "ct"}, "camera"),
    ("not an object", [1, 2, 3], "should be an object"),
    ("not JSON", "{dataset: ct", "json"),
    ("empty", "", "json"),
]


@pytest.mark.parametrize("what,body,says", BAD_VIEWS, ids=[b[0] for b in BAD_VIEWS])
def test_a_bad_view_is_refused_naming_what_is_wrong(client, what, body, says):
    content = body if isinstance(body, str) else json.dumps(body, allow_nan=True)
    r = client.post("/api/v1/views", content=content, headers={"content-type": "application/json"})
    assert r.status_code == 400, r.text
    err = r.json()["error"]
    assert err["code"] == "invalid_request" and says.lower() in err["message"].lower(), err


def test_an_oversized_view_is_refused_unread(client):
    huge = json.dumps(bad(layout="x" * MAX_VIEW_BYTES))
    r = client.post("/api/v1/views", content=huge, headers={"content-type": "application/json"})
    assert r.status_code == 413 and r.json()["error"]["code"] == "too_large"
    assert str(MAX_VIEW_BYTES) in r.json()["error"]["message"]


@pytest.mark.parametrize("vid,status,code", [
    ("AAAAAAAAAAAAAAAA", 404, "not_found"),            # well formed, never saved
    ("short", 400, "invalid_request"),
    ("AAAAAAAAAAAAAAA%0A", 400, "invalid_request"),    # a trailing newline is not an id
    ("..%2F..%2Fetc%2Fpasswd", 404, "not_found"),       # no route: the id is one path segment
    ("A" * 5000, 400, "invalid_request"),
])
def test_a_bad_view_id_gets_a_coded_error(client, vid, status, code):
    r = client.get(f"/api/v1/views/{vid}")
    assert r.status_code == status, r.text
    assert r.json()["error"]["code"] == code
    assert len(r.json()["error"]["message"]) < 200  # a long id is not echoed whole


def test_the_store_keeps_the_views_used_last(tmp_path):
    # Anyone may save a view: a full store lets the least recently used go, not refuse links.
    store = Store(tmp_path / "views.sqlite3")
    for i in range(5):
        store.put_view(f"v{i}", f"{{\"n\": {i}}}", limit=3)
    with sqlite3.connect(tmp_path / "views.sqlite3") as db:
        kept = sorted(r[0] for r in db.execute("SELECT id FROM views"))
    assert kept == ["v2", "v3", "v4"]
    store.get_view("v2")  # opened: now the most recently used
    store.put_view("v5", "{}", limit=3)
    with pytest.raises(Exception, match="no view 'v3'"):
        store.get_view("v3")
    assert store.get_view("v2") == "{\"n\": 2}"
    store.close()

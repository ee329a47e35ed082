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


def bad(**changes):
    return {**VIEW, **changes}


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
    ("a clip box inside out", bad(clip_box={"min": [5, 0, 0], "max": [1, 1, 1]}), "clip_box"),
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

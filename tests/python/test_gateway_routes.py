"""The gateway's REST routes and live sessions in this process, with a fake cluster
(gateway_inprocess.py): validation errors, the dataset listing, flight paths in a real SQLite
file, offline-job validation, snapshots and a session's first view."""
from __future__ import annotations

import json
import math
import sqlite3

import numpy as np
import pytest

from gateway_harness import BAD_REST, body_kwargs, spb
from gateway_inprocess import DATASETS, gateway


@pytest.fixture(scope="module")
def app(tmp_path_factory):
    with gateway(tmp_path_factory.mktemp("gateway_routes")) as (client, cluster):
        yield client, cluster


@pytest.fixture
def client(app):
    return app[0]


@pytest.mark.parametrize("method,url,body,status,code", BAD_REST,
                         ids=[f"{m} {u} {i}" for i, (m, u, *_) in enumerate(BAD_REST)])
def test_bad_rest_input_gets_a_coded_error(client, method, url, body, status, code):
    kw = body_kwargs(body)
    r = client.request(method.upper(), url, **kw)
    assert r.status_code == status, r.text
    err = r.json()["error"]
    assert err["code"] == code and err["message"] and "Traceback" not in r.text


@pytest.mark.parametrize("url,body,where", [
    ("/api/v1/flightpaths", {"keyframes": []}, "name"),
    ("/api/v1/flightpaths", {"name": "x", "keyframes": [{"t": 0, "camera": {"eye": [1, 2]}}]}, "keyframes.0.camera.eye"),
    ("/api/v1/flightpaths", {"name": "x", "space": "screen", "keyframes": []}, "space"),
    ("/api/v1/jobs", {"dataset": "ct"}, "path"),
    ("/api/v1/jobs", {"path": "axisorbit", "width": "800"}, "width"),
    ("/api/v1/jobs", {"path": "axisorbit", "fps": "30"}, "fps"),
    ("/api/v1/jobs", {"path": "axisorbit", "settings": {"mode": "xray"}}, "settings.mode"),
    ("/api/v1/jobs", {"path": "axisorbit", "settings": {"clip": {"normal": [0, 1]}}}, "settings.clip.normal"),
    ("/api/v1/datasets/ct/snapshot", {"camera": {"eye": [1, 2, 3], "center": [0, 0, 0]}}, "camera.up"),
])
def test_a_malformed_body_is_invalid_request_naming_the_field(client, url, body, where):
    r = client.post(url, json=body)
    assert r.status_code == 400, r.text
    err = r.json()["error"]
    assert err["code"] == "invalid_request" and err["message"].startswith(where)


def test_the_core_sets_the_limits(client):
    camera = {"eye": [30, 20, 40], "center": [5, 5, 5], "up": [0, 1, 0]}
    too_fine = client.post("/api/v1/datasets/ct/snapshot", json={"camera": camera, "step": 0.005})
    assert too_fine.status_code == 400
    assert too_fine.json()["error"]["message"] == "step must be between 0.01 and 100 voxels"
    many = [[i / 4097, 0.5] for i in range(4097)]
    r = client.post("/api/v1/datasets/ct/snapshot",
                    json={"camera": camera, "tf": {"opacity": many, "color": [[0, 1, 1, 1]]}})
    assert r.status_code == 400
    assert r.json()["error"]["message"] == "transfer function has more than 4096 opacity points"


def expected_first_view(dims, spacing, z_up):
    """The core's orbit at azimuth 30, elevation 20, 3 half diagonals; for a z-up volume, y and z
    of the eye's offset from the centre exchanged (client-web's defaultCamera)."""
    hi = (np.array(dims) - 1) * np.array(spacing)
    centre, radius = hi / 2, 3 * np.linalg.norm(hi) / 2
    az, el = math.radians(30), math.radians(20)
    d = radius * np.array([math.sin(az) * math.cos(el), math.sin(el), math.cos(az) * math.cos(el)])
    eye = centre + (d[[0, 2, 1]] if z_up else d)
    return {"eye": eye.tolist(), "center": centre.tolist(), "up": [0, 0, 1] if z_up else [0, 1, 0],
            "fov": 30}


def test_datasets_are_listed_with_their_first_view(client):
    listed = {d["id"]: d for d in client.get("/api/v1/datasets").json()["datasets"]}
    assert set(listed) == set(DATASETS)
    for name, (dims, spacing) in DATASETS.items():
        d = listed[name]
        assert d["dims"] == list(dims) and d["spacing"] == list(spacing)
        assert sum(d["histogram"]["counts"]) == math.prod(dims)
        assert d["default_preset"] == ("bone" if name == "ct" else "grayscale")
        want = expected_first_view(dims, spacing, z_up=name == "ct")
        assert set(d["default_camera"]) == set(want)
        for k in ("eye", "center", "up"):
            assert d["default_camera"][k] == pytest.approx(want[k])
        assert d["default_camera"]["fov"] == 30
        assert client.get(f"/api/v1/datasets/{name}").json() == d


def test_a_session_without_a_camera_starts_at_the_first_view(client):
    want = client.get("/api/v1/datasets/ct").json()["default_camera"]
    with client.websocket_connect("/ws") as ws:
        ws.send_bytes(spb.ClientMessage(hello=spb.Hello(dataset="ct", width=64, height=48)).SerializeToString())
        m = spb.ServerMessage()
        m.ParseFromString(ws.receive_bytes())
        c = m.session_info.camera
        assert [c.eye.x, c.eye.y, c.eye.z] == pytest.approx(want["eye"])
        assert [c.up.x, c.up.y, c.up.z] == pytest.approx(want["up"]) and c.fov_deg == 30
        while True:  # refined in steps; the last is full size at the still quality
            m.ParseFromString(ws.receive_bytes())
            if m.WhichOneof("body") == "frame" and m.frame.refined:
                break
        assert (m.frame.width, m.frame.height, m.frame.quality) == (64, 48, 90)
        assert m.frame.camera.eye.y == pytest.approx(want["eye"][1])


def test_a_snapshot_is_the_cluster_frame_for_the_request(app):
    client, cluster = app
    r = client.get("/api/v1/datasets/blob/snapshot", params={"width": 40, "height": 30, "tf": "hot"})
    assert r.status_code == 200 and r.headers["content-type"] == "image/png"
    asked = cluster.requests[-1]
    assert asked["dataset"] == "blob" and asked["png"] and asked["tf"].id == "preset-hot-8"
    assert (asked["settings"].width, asked["settings"].height) == (40, 30)
    default = client.get("/api/v1/datasets/blob/snapshot", params={"format": "jpeg", "quality": 70})
    assert default.headers["content-type"] == "image/jpeg"
    asked = cluster.requests[-1]
    assert (asked["settings"].width, asked["settings"].height) == (800, 600)  # the core's default
    e = asked["camera"].eye
    want = expected_first_view(*DATASETS["blob"], z_up=False)["eye"]  # the core's orbit, y up
    assert [e.x, e.y, e.z] == pytest.approx(want)
    assert client.get("/api/v1/datasets/blob/snapshot", params={"width": 40, "height": 30, "tf": "hot"}).content == r.content


def keyframes(n, seconds):
    out = []
    for i in range(n):
        az = 2 * math.pi * i / n
        out.append({"t": seconds * i / (n - 1), "camera": {
            "eye": [5 + 30 * math.sin(az), 4.5, 5 + 30 * math.cos(az)], "center": [5.5, 4.5, 5], "up": [0, 1, 0]}})
    return out


def test_flight_paths_are_kept_in_sqlite(tmp_path):
    with gateway(tmp_path) as (client, _):
        made = client.post("/api/v1/flightpaths", json={"name": " around ", "dataset": "ct",
                                                        "keyframes": keyframes(4, 3.0)})
        assert made.status_code == 201, made.text
        pid = made.json()["id"]
        assert made.json()["name"] == "around" and made.json()["frames"] == 4
        assert made.json()["duration"] == 3.0 and made.json()["dataset"] == "ct"
        got = client.get(f"/api/v1/flightpaths/{pid}").json()
        assert got["keyframes"][1]["camera"]["eye"] == pytest.approx(keyframes(4, 3.0)[1]["camera"]["eye"])
        assert got["keyframes"][0]["camera"]["fov"] == 30  # the document's fov
        assert client.patch(f"/api/v1/flightpaths/{pid}", json={"name": "renamed"}).json()["name"] == "renamed"
        listing = client.get("/api/v1/flightpaths").json()["flightpaths"]
        assert [p["id"] for p in listing if not p["builtin"]] == [pid]
        assert {"axisorbit", "typicalview"} <= {p["id"] for p in listing if p["builtin"]}
        volume = client.post("/api/v1/flightpaths", json={"name": "v", "dataset": "blob", "space": "volume", "keyframes": [
            {"t": 0, "center": [0, 0, 0], "eye_dir": [0, 0, 1], "distance": 2, "up": [0, 1, 0]},
            {"t": 1, "center": [0, 0, 0], "eye_dir": [1, 0, 0], "distance": 2, "up": [0, 1, 0]}]})
        assert volume.status_code == 201, volume.text
        placed = client.get(f"/api/v1/flightpaths/{volume.json()['id']}").json()["keyframes"]
        half_diagonal = np.linalg.norm([3.5, 3.5, 3.5]) / 2
        assert placed[0]["camera"]["eye"] == pytest.approx([1.75, 1.75, 1.75 + 2 * half_diagonal])
        assert client.post("/api/v1/flightpaths", json={"name": "v", "space": "volume",
                                                        "keyframes": keyframes(2, 1)}).status_code == 400
    with sqlite3.connect(tmp_path / "gateway.sqlite3") as db:  # on disk, in world space
        (name, stored), = db.execute("SELECT name, keyframes FROM flight_paths WHERE id = ?", (pid,))
    assert name == "renamed" and [k["t"] for k in json.loads(stored)] == [0, 1, 2, 3]
    with gateway(tmp_path) as (client, _):  # a new gateway on the same file
        assert client.get(f"/api/v1/flightpaths/{pid}").json()["name"] == "renamed"
        assert client.delete(f"/api/v1/flightpaths/{pid}").status_code == 204
        assert client.get(f"/api/v1/flightpaths/{pid}").json()["error"]["code"] == "not_found"
        assert client.delete(f"/api/v1/flightpaths/{pid}").status_code == 404


def test_a_job_takes_the_dataset_default_preset(tmp_path):
    with gateway(tmp_path) as (client, _):
        pid = client.post("/api/v1/flightpaths", json={"name": "j", "keyframes": keyframes(2, 1.0)}).json()["id"]
        job = client.post("/api/v1/jobs", json={"path": pid, "dataset": "ct", "width": 32, "height": 24, "fps": 4})
        assert job.status_code == 201, job.text
        assert job.json()["tf"] == "bone" and job.json()["total"] == 5 and job.json()["fps"] == 4
        other = client.post("/api/v1/jobs", json={"path": pid, "dataset": "blob", "width": 32, "height": 24,
                                                  "settings": {"step": 0.5, "clip": {"normal": [0, 0, 1], "offset": 2}}})
        assert other.status_code == 201, other.text
        assert other.json()["tf"] == "grayscale"
        assert other.json()["settings"] == {"step": 0.5, "clip": {"normal": [0, 0, 1], "offset": 2}}
        assert other.json()["width"] == 32


def test_a_page_on_another_site_cannot_open_a_session(client):
    # Before: any Origin was accepted, so any web page the user visits could open a session on
    # the gateway and read frames of their data.
    from starlette.websockets import WebSocketDisconnect
    for origin in ("http://evil.example", "null", "http://testserver.evil.example"):
        with pytest.raises(WebSocketDisconnect) as refused:
            with client.websocket_connect("/ws", headers={"origin": origin}):
                pass
        assert refused.value.code == 1008
    for origin in ("http://testserver", None):  # its own page, and clients that are not browsers
        headers = {"origin": origin} if origin else {}
        with client.websocket_connect("/ws", headers=headers) as ws:
            ws.send_bytes(spb.ClientMessage(hello=spb.Hello(dataset="ct", width=8, height=8)).SerializeToString())
            m = spb.ServerMessage()
            m.ParseFromString(ws.receive_bytes())
            assert m.WhichOneof("body") == "session_info"

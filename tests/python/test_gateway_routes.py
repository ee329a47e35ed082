"""The gateway's REST routes and live sessions in this process, with a fake cluster
(gateway_inprocess.py): validation errors, the dataset listing, flight paths in a real SQLite
file, offline-job validation, snapshots and a session's first view."""
from __future__ import annotations

import json
import math
import sqlite3

import numpy as np
import pytest

from gateway_harness import BAD_REST, body_kwargs, rpb, spb
from gateway_inprocess import DATASETS, Config, gateway, raw_request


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


# -- hostile requests (issue 16) ------------------------------------------------------------------

MiB = 1 << 20
LIMIT = Config.max_body_bytes  # the default (4 MiB)


def pieces(total, size=64 << 10):
    """`total` bytes of a JSON body that never ends, in pieces of `size`."""
    yield b'{"name": "' + b"x" * (size - 10)
    for _ in range(total // size - 1):
        yield b"x" * size


def test_a_body_over_the_limit_gets_413_without_being_read(client):
    # Before: no limit, so the gateway read and parsed all 16 MB (then answered 400).
    url = "/api/v1/flightpaths"
    json_type = ("content-type", "application/json")
    status, body, read = raw_request(client, "POST", url, pieces(16 * MiB),
                                     [json_type, ("content-length", str(16 * MiB))])
    assert (status, read) == (413, 0)
    assert json.loads(body)["error"]["code"] == "too_large"
    # Chunked, without a length: read until past the limit, not further.
    status, body, read = raw_request(client, "POST", url, pieces(16 * MiB), [json_type])
    assert status == 413 and read == LIMIT // (64 << 10) + 1
    assert json.loads(body)["error"]["code"] == "too_large"
    r = client.post(url, content=b"[" * (16 * MiB), headers=dict([json_type]))
    assert r.status_code == 413 and r.json()["error"]["code"] == "too_large"
    # A body of exactly the limit is served, with or without its length.
    doc = json.dumps({"name": "at the limit", "keyframes": keyframes(2, 1.0)}).encode()
    doc += b" " * (LIMIT - len(doc))
    for headers in ([json_type, ("content-length", str(LIMIT))], [json_type]):
        status, body, _ = raw_request(client, "POST", url, [doc[i:i + 65536] for i in range(0, LIMIT, 65536)],
                                      headers)
        assert status == 201, body


def test_a_flight_path_has_at_most_10000_keyframes(client):
    # Before: any number (a 1 MiB body holds 18,000 of these).
    def path(n):
        frames = [{"t": i, "eye": [0, 0, 30], "center": [0, 0, 0], "up": [0, 1, 0]} for i in range(n)]
        return json.dumps({"name": "long", "keyframes": frames}, separators=(",", ":"))

    json_type = {"content-type": "application/json"}
    r = client.post("/api/v1/flightpaths", content=path(10_001), headers=json_type)
    assert r.status_code == 400, r.text[:200]
    assert r.json()["error"]["message"].startswith("keyframes:") and "10000" in r.json()["error"]["message"]
    made = client.post("/api/v1/flightpaths", content=path(10_000), headers=json_type)
    assert made.status_code == 201 and made.json()["frames"] == 10_000
    client.delete(f"/api/v1/flightpaths/{made.json()['id']}")


def test_at_most_1000_flight_paths_are_saved(tmp_path):
    # Before: any number.
    with gateway(tmp_path) as (client, _):
        pass
    with sqlite3.connect(tmp_path / "gateway.sqlite3") as db:
        stored = json.dumps([{"t": 0, "camera": {"eye": [0, 0, 30], "center": [0, 0, 0], "up": [0, 1, 0]}}])
        db.executemany("INSERT INTO flight_paths VALUES (?, 'p', NULL, ?, 0, 0)",
                       [(f"p{i}", stored) for i in range(999)])
    with gateway(tmp_path) as (client, _):
        body = {"name": "one more", "keyframes": keyframes(2, 1.0)}
        last = client.post("/api/v1/flightpaths", json=body)
        assert last.status_code == 201, last.text
        refused = client.post("/api/v1/flightpaths", json=body)
        assert refused.status_code == 409 and refused.json()["error"]["code"] == "conflict"
        assert "1000" in refused.json()["error"]["message"]
        assert client.delete("/api/v1/flightpaths/p0").status_code == 204
        assert client.post("/api/v1/flightpaths", json=body).status_code == 201


def test_an_id_with_a_trailing_newline_is_not_an_id(client):
    # Before: `re.match` with `$` let "ct\n" through: a dataset, flight path or job by that name
    # was looked up (404), and an ingestion would name its new folder "fresh\n".
    for method, url, body in (
            ("GET", "/api/v1/datasets/ct%0A", None),
            ("GET", "/api/v1/datasets/ct%0A/snapshot", None),
            ("POST", "/api/v1/datasets/ct%0A/snapshot",
             {"camera": {"eye": [30, 20, 40], "center": [5, 5, 5], "up": [0, 1, 0]}}),
            ("GET", "/api/v1/flightpaths/axisorbit%0A", None),
            ("DELETE", "/api/v1/flightpaths/axisorbit%0A", None),
            ("GET", "/api/v1/flightpaths/axisorbit?dataset=ct%0A", None),
            ("POST", "/api/v1/flightpaths", {"name": "n", "dataset": "ct\n", "keyframes": keyframes(2, 1.0)}),
            ("POST", "/api/v1/jobs", {"path": "axisorbit\n", "dataset": "ct"}),
            ("POST", "/api/v1/jobs", {"path": "axisorbit", "dataset": "ct\n"}),
            ("GET", "/api/v1/jobs/0123abcd%0A", None),
            ("POST", "/api/v1/ingestions", {"name": "fresh\n", "inputs": ["ct/volume.raw"],
                                            "dims": [12, 10, 6], "dtype": "uint8"}),
            ("GET", "/api/v1/ingestions/0123abcd%0A", None)):
        r = client.request(method, url, json=body)
        assert r.status_code == 400, f"{method} {url}: {r.text}"
        err = r.json()["error"]
        assert err["code"] == "invalid_request" and "not a valid id" in err["message"]
    with client.websocket_connect("/ws") as ws:
        hello = spb.Hello(dataset="ct\n", width=8, height=8)
        ws.send_bytes(spb.ClientMessage(hello=hello).SerializeToString())
        m = spb.ServerMessage()
        m.ParseFromString(ws.receive_bytes())
        assert m.error.code == rpb.ERROR_CODE_INVALID_REQUEST and "not a valid id" in m.error.message


def test_sessions_beyond_the_limit_are_told_to_try_again_later(tmp_path):
    # Before: no limit, each session with its own 60 Hz tick.
    from starlette.websockets import WebSocketDisconnect
    hello = spb.ClientMessage(hello=spb.Hello(dataset="ct", width=8, height=8)).SerializeToString()

    def opened(ws):
        ws.send_bytes(hello)
        m = spb.ServerMessage()
        m.ParseFromString(ws.receive_bytes())
        return m.WhichOneof("body") == "session_info"

    with gateway(tmp_path, max_sessions=2) as (client, _):
        with client.websocket_connect("/ws") as one, client.websocket_connect("/ws") as two:
            assert opened(one) and opened(two)
            with client.websocket_connect("/ws") as three:
                with pytest.raises(WebSocketDisconnect) as refused:
                    opened(three)
            assert refused.value.code == 1013 and "try again later" in refused.value.reason
        with client.websocket_connect("/ws") as again:  # the two have closed
            assert opened(again)


def test_a_preflight_is_answered_without_a_token(tmp_path):
    # Before: the token check ran first and answered the browser's preflight 401.
    origin = "http://app.example"
    with gateway(tmp_path, token="s3cret", cors_origins=[origin]) as (client, _):
        preflight = client.options("/api/v1/datasets", headers={
            "origin": origin, "access-control-request-method": "GET",
            "access-control-request-headers": "authorization"})
        assert preflight.status_code == 200, preflight.text
        assert preflight.headers["access-control-allow-origin"] == origin
        assert "authorization" in preflight.headers["access-control-allow-headers"].lower()
        refused = client.get("/api/v1/datasets", headers={"origin": origin})
        assert refused.status_code == 401 and refused.headers["access-control-allow-origin"] == origin
        allowed = client.get("/api/v1/datasets", headers={"origin": origin, "authorization": "Bearer s3cret"})
        assert allowed.status_code == 200
        foreign = client.options("/api/v1/datasets", headers={
            "origin": "http://evil.example", "access-control-request-method": "GET"})
        assert "access-control-allow-origin" not in foreign.headers

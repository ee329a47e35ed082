"""The gateway as real processes: python -m gateway in front of a real render cluster
(rendasunder-cluster on loopback), spoken to over HTTP and WebSocket as a browser or a script
would."""
from __future__ import annotations

import contextlib
import json
import math
import os
import struct
import subprocess
import sys
import threading
import time
import zipfile
import zlib
from pathlib import Path

import httpx
import pytest
from websockets.exceptions import ConnectionClosed

from gateway_harness import (BAD_REST, CT_CENTRE, ROOT, Gateway, Live, body_kwargs, camera,
                             cluster_and_gateway, free_port, rpb, spb)
from test_cluster import BIN, ENV, Cluster, SplitCluster, ct_head


@pytest.fixture(scope="module")
def stack(tmp_path_factory):
    with cluster_and_gateway(tmp_path_factory.mktemp("gateway"), workers=2) as s:
        yield s


@pytest.fixture
def gw(stack):
    return stack[1]


def png_pixels(data: bytes) -> tuple[int, int, bytes]:
    """Decodes the 8-bit RGB PNGs the core writes (no palette, no interlace)."""
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    pos, idat, w = 8, b"", 0
    while pos < len(data):
        n, kind = struct.unpack(">I4s", data[pos:pos + 8])
        chunk = data[pos + 8:pos + 8 + n]
        if kind == b"IHDR":
            w, h, depth, colour = struct.unpack(">IIBB", chunk[:10])
            assert depth == 8 and colour in (2, 6)
            bpp = 3 if colour == 2 else 4
        elif kind == b"IDAT":
            idat += chunk
        pos += 12 + n
    raw, stride, out, prev = zlib.decompress(idat), w * bpp, bytearray(), bytearray(w * bpp)
    for y in range(h):
        f, line = raw[y * (stride + 1)], bytearray(raw[y * (stride + 1) + 1:(y + 1) * (stride + 1)])
        for i in range(stride):
            a = line[i - bpp] if i >= bpp else 0
            b, c = prev[i], prev[i - bpp] if i >= bpp else 0
            if f == 1: line[i] = (line[i] + a) & 255
            elif f == 2: line[i] = (line[i] + b) & 255
            elif f == 3: line[i] = (line[i] + (a + b) // 2) & 255
            elif f == 4:
                p = a + b - c
                pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
                line[i] = (line[i] + (a if pa <= pb and pa <= pc else b if pb <= pc else c)) & 255
        out += line
        prev = line
    return w, h, bytes(out)


def assert_same_picture(png_a: bytes, png_b: bytes, strays: int = 0) -> None:
    """The cluster's own bar (test_cluster.py): the same picture up to 1/255 per channel. Frames
    of one scene may be planned differently (bricks move as costs are learnt), and tile pieces
    are half precision, so the last bit of a channel may differ between two plans. `strays`:
    channels that may differ by 2 (of cameras a last bit apart), none by more."""
    (w, h, a), (w2, h2, b) = png_pixels(png_a), png_pixels(png_b)
    assert (w, h) == (w2, h2)
    differences = [abs(x - y) for x, y in zip(a, b)]
    assert max(differences) <= (2 if strays else 1)
    assert sum(d > 1 for d in differences) <= strays


def cluster_render(cluster, out: Path, *args) -> bytes:
    cluster.render(out, *args)
    return out.read_bytes()


# -- REST ---------------------------------------------------------------------------------------

def test_datasets_are_listed_with_their_histogram(gw):
    r = gw.get("/api/v1/datasets")
    assert r.status_code == 200
    (ct,) = [d for d in r.json()["datasets"] if d["id"] == "ct"]
    assert ct["dims"] == [256, 256, 108] and ct["bits"] == 8 and ct["bytes"] == 256 * 256 * 108
    assert ct["spacing"] == pytest.approx([0.9570312, 0.9570312, 1.5])
    counts = ct["histogram"]["counts"]
    assert len(counts) == 256 and sum(counts) == pytest.approx(ct["bytes"], rel=0.05)
    assert gw.get("/api/v1/datasets/ct").json()["histogram"]["counts"] == counts


def test_presets_come_from_the_core(gw):
    presets = gw.get("/api/v1/presets").json()["presets"]
    assert set(presets) == {"grayscale", "bone", "hot", "viridis", "cool-warm", "labels"}
    out = subprocess.run([str(BIN / "rendasunder-render"), "--print-presets", "16"],
                         capture_output=True, text=True, check=True).stdout
    assert gw.get("/api/v1/presets?bits=16").json()["presets"] == json.loads(out)


def test_snapshot_get_equals_the_cluster_render(stack, tmp_path):
    cluster, gw = stack
    r = gw.get("/api/v1/datasets/ct/snapshot", params={
        "azimuth": 40, "elevation": 25, "distance": 2.5, "width": 240, "height": 180,
        "format": "png", "tf": "bone", "shading": "true"})
    assert r.status_code == 200 and r.headers["content-type"] == "image/png"
    want = cluster_render(cluster, tmp_path / "want.png", "--orbit", 40, 25, 2.5, "--size",
                          "240x180", "--shading")
    # The gateway places the orbit camera in double precision, the CLI in single: a ray a last
    # bit apart may take its sample on the other side of a voxel, and a channel or two of the
    # 129,600 differ by 2 (1 of them here).
    assert_same_picture(r.content, want, strays=4)


def test_snapshot_post_equals_the_cluster_render(stack, tmp_path):
    cluster, gw = stack
    tf = {"opacity": [[0, 0], [70, 0], [120, 0.3], [255, 0.8]],
          "color": [[0, 0.1, 0.1, 0.3], [128, 0.9, 0.5, 0.2], [255, 1, 1, 0.9]]}
    eye, up = [300.0, 420.0, 200.0], [0.0, 0.0, 1.0]
    r = gw.post("/api/v1/datasets/ct/snapshot", json={
        "camera": {"eye": eye, "center": list(CT_CENTRE), "up": up, "fov": 40},
        "tf": tf, "width": 200, "height": 160, "format": "png"})
    assert r.status_code == 200, r.text
    (tmp_path / "tf.json").write_text(json.dumps(tf))
    want = tmp_path / "want.png"
    subprocess.run([str(BIN / "rendasunder-render"), "--coordinator", cluster.url, "--dataset", "ct",
                    "--data", str(cluster.data), "--tf", str(tmp_path / "tf.json"),
                    "--eye", *map(str, eye), "--center", *map(str, CT_CENTRE), "--up", *map(str, up),
                    "--fov", "40", "--size", "200x160", "--out", str(want)], check=True, env=ENV)
    assert_same_picture(r.content, want.read_bytes())
    jpeg = gw.post("/api/v1/datasets/ct/snapshot", json={
        "camera": {"eye": eye, "center": list(CT_CENTRE), "up": up}, "format": "jpeg",
        "quality": 50, "width": 64, "height": 48})
    assert jpeg.headers["content-type"] == "image/jpeg" and jpeg.content[:2] == b"\xff\xd8"


def test_a_clip_plane_cuts_as_the_cli_does(stack, tmp_path):
    cluster, gw = stack
    body = {"camera": {"eye": [330, 560, 150], "center": list(CT_CENTRE), "up": [0, 0, 1]},
            "tf": "bone", "width": 160, "height": 120, "format": "png"}
    whole = gw.post("/api/v1/datasets/ct/snapshot", json=body)
    cut = gw.post("/api/v1/datasets/ct/snapshot", json={**body, "clip": {"normal": [0, 1, 0], "offset": 122}})
    assert cut.status_code == 200, cut.text
    want = cluster_render(cluster, tmp_path / "cut.png", "--eye", 330, 560, 150, "--center",
                          *CT_CENTRE, "--up", 0, 0, 1, "--size", "160x120", "--clip", 0, 1, 0, 122)
    assert_same_picture(cut.content, want)
    assert png_pixels(cut.content) != png_pixels(whole.content)
    bad = gw.post("/api/v1/datasets/ct/snapshot", json={**body, "clip": {"normal": [0, 1], "offset": 1}})
    assert bad.status_code == 400 and bad.json()["error"]["code"] == "invalid_request"


@pytest.mark.parametrize("method,url,body,status,code", BAD_REST, ids=[f"{m} {u} {i}" for i, (m, u, *_ ) in enumerate(BAD_REST)])
def test_bad_rest_input_gets_a_coded_error(gw, method, url, body, status, code):
    kw = body_kwargs(body)
    r = httpx.request(method.upper(), gw.url + url, timeout=30, **kw)
    assert r.status_code == status, r.text
    err = r.json()["error"]
    assert err["code"] == code and err["message"] and "Traceback" not in r.text
    assert gw.get("/healthz").status_code == 200  # still serving


def test_metrics_count_frames(gw):
    gw.get("/api/v1/datasets/ct/snapshot?width=32&height=24")
    text = gw.get("/metrics").text
    assert 'rendasunder_frames_total{kind="snapshot"}' in text
    assert "rendasunder_frame_latency_seconds_bucket" in text
    assert 'rendasunder_worker_project_ms{worker="0"}' in text
    assert 'rendasunder_bytes_moved_total{kind="tile"}' in text


# -- live sessions ------------------------------------------------------------------------------

def test_a_session_gets_frames_that_follow_the_camera(gw):
    live = Live(gw.ws_url)
    try:
        info = live.hello(width=320, height=240)
        assert info.dataset.id == "ct" and list(info.dataset.dims) == [256, 256, 108]
        first = live.until("frame", accept=lambda f: f.refined)
        assert first.width == 320 and first.height == 240 and first.image[:2] == b"\xff\xd8"
        # Every projected brick's rectangle and its worker, for the client's worker tint.
        fps = first.stats.footprints
        assert fps and {f.worker for f in fps} <= {0, 1}
        assert all(0 <= f.rect.x0 < f.rect.x1 <= 320 and 0 <= f.rect.y0 < f.rect.y1 <= 240 for f in fps)
        live.send(camera=spb.CameraUpdate(camera=camera((40, 60, 300), CT_CENTRE, (0, 1, 0)),
                                          moving=False, sequence=7, client_time_ms=123.0))
        second = live.until("frame", accept=lambda f: f.camera_sequence == 7 and f.refined)
        assert second.client_time_ms == 123.0 and second.image != first.image
        assert second.camera.eye.z == pytest.approx(300)
        live.send(ping=spb.Ping(client_time_ms=5))
        assert live.until("pong").client_time_ms == 5
    finally:
        live.close()


def test_a_session_without_a_camera_starts_at_the_first_view_of_the_listing(gw):
    ct = gw.get("/api/v1/datasets/ct").json()
    assert ct["default_preset"] == "bone" and ct["default_camera"]["up"] == [0, 0, 1]
    live = Live(gw.ws_url)
    try:
        c = live.hello(width=64, height=48).camera
        assert [c.eye.x, c.eye.y, c.eye.z] == pytest.approx(ct["default_camera"]["eye"])
        assert [c.center.x, c.center.y, c.center.z] == pytest.approx(list(CT_CENTRE), abs=0.01)
    finally:
        live.close()


def test_moving_gives_reduced_frames_then_a_full_one(gw):
    live = Live(gw.ws_url)
    try:
        live.hello(width=480, height=360)
        live.until("frame", accept=lambda f: f.refined)
        # A frame rate no renderer here can hold at full resolution: the ladder must step down.
        live.send(settings=spb.SessionSettings(target_fps=100))
        frames = []
        stop = time.time() + 2.5
        seq = 0
        while time.time() < stop:
            seq += 1
            az = math.radians(seq * 3)
            eye = (CT_CENTRE[0] + 400 * math.sin(az), CT_CENTRE[1], CT_CENTRE[2] + 400 * math.cos(az))
            live.send(camera=spb.CameraUpdate(camera=camera(eye, CT_CENTRE, (0, 1, 0)), moving=True,
                                              sequence=seq))
            try:
                while True:
                    m = live.recv(timeout=0.03)
                    if m.WhichOneof("body") == "frame":
                        frames.append(m.frame)
            except TimeoutError:
                pass
        moving = [f for f in frames if f.camera_sequence]
        assert len(moving) >= 5
        assert any(f.resolution_level > 0 or f.scale < 1 for f in moving[2:])
        assert not any(f.refined for f in moving if f.camera_sequence < seq)
        # Still: refined in steps up to full resolution and the still quality.
        final = live.until("frame", timeout=20, accept=lambda f: f.refined)
        assert final.camera_sequence == seq and final.scale == 1 and final.resolution_level == 0
        assert final.width == 480 and final.quality == 90
    finally:
        live.close()


def test_bad_session_messages_get_coded_errors_and_the_session_goes_on(gw):
    live = Live(gw.ws_url)
    try:
        live.send(camera=spb.CameraUpdate(camera=camera((1, 2, 3), (0, 0, 0), (0, 1, 0))))
        assert live.until("error").code == rpb.ERROR_CODE_INVALID_REQUEST  # before hello
        live.send(hello=spb.Hello(dataset="nope", width=100, height=100))
        assert live.until("error").code == rpb.ERROR_CODE_UNKNOWN_DATASET
        live.send(hello=spb.Hello(dataset="../etc", width=100, height=100))
        assert live.until("error").code == rpb.ERROR_CODE_INVALID_REQUEST
        live.send(hello=spb.Hello(dataset="ct", width=100000, height=100))
        assert live.until("error").code == rpb.ERROR_CODE_TOO_LARGE
        live.hello(width=160, height=120)
        live.ws.send(b"\xff\xff\xff garbage")
        assert live.until("error").code == rpb.ERROR_CODE_INVALID_REQUEST
        live.ws.send("text, not protobuf")
        assert live.until("error").code == rpb.ERROR_CODE_INVALID_REQUEST
        live.ws.send(b"\x00" * (200 << 10))
        assert live.until("error").code == rpb.ERROR_CODE_TOO_LARGE
        nan = float("nan")
        live.send(camera=spb.CameraUpdate(camera=camera((nan, 0, 0), CT_CENTRE, (0, 1, 0))))
        assert "finite" in live.until("error").message
        live.send(camera=spb.CameraUpdate(camera=camera(CT_CENTRE, CT_CENTRE, (0, 1, 0))))
        assert "coincide" in live.until("error").message
        live.send(viewport=spb.Viewport(width=-3, height=10))
        assert live.until("error").code == rpb.ERROR_CODE_INVALID_REQUEST
        live.send(settings=spb.SessionSettings(quality=0))
        assert live.until("error").code == rpb.ERROR_CODE_INVALID_REQUEST
        live.send(transfer_function=spb.TransferFunctionChange(preset="plaid"))
        assert live.until("error").code == rpb.ERROR_CODE_NOT_FOUND
        bad_tf = rpb.TransferFunction()
        bad_tf.opacity.add(value=0, alpha=5)
        bad_tf.color.add(value=0, r=1, g=1, b=1)
        live.send(transfer_function=spb.TransferFunctionChange(body=bad_tf))
        assert live.until("error").code == rpb.ERROR_CODE_INVALID_REQUEST
        live.send(joystick=spb.Joystick(yaw=nan))
        assert live.until("error").code == rpb.ERROR_CODE_INVALID_REQUEST
        live.send(flight_path=spb.FlightPathControl(action=spb.FlightPathControl.ACTION_PLAY, path="nope"))
        assert live.until("error").code == rpb.ERROR_CODE_NOT_FOUND
        # Still serving: a good camera renders.
        live.send(camera=spb.CameraUpdate(camera=camera((40, 60, 300), CT_CENTRE, (0, 1, 0)), sequence=9))
        assert live.until("frame", accept=lambda f: f.camera_sequence == 9).refined
    finally:
        live.close()


def test_a_message_flood_is_coalesced_then_closed(gw):
    live = Live(gw.ws_url)
    live.hello(width=64, height=48)
    stick = spb.ClientMessage(joystick=spb.Joystick()).SerializeToString()  # no reply to read
    closed = None
    deadline = time.time() + 15
    try:
        while time.time() < deadline:
            for _ in range(200):
                live.ws.send(stick)
            time.sleep(0.05)
    except ConnectionClosed as e:
        closed = e
    if closed is None:
        try:
            while True:
                live.recv(timeout=5)
        except ConnectionClosed as e:
            closed = e
    assert closed.rcvd is not None and closed.rcvd.code == 1008 and "flood" in closed.rcvd.reason
    assert gw.get("/healthz").status_code == 200


def test_a_still_scene_is_refined_then_accumulated_and_a_change_drops_what_is_stale(gw):
    # The full frame, then the mean of jittered frames (issue 18); a camera sent while that mean
    # is rendered makes it stale, and it never reaches the client.
    live = Live(gw.ws_url)
    try:
        live.hello(width=320, height=240)
        live.send(camera=spb.CameraUpdate(camera=camera((40, 60, 300), CT_CENTRE, (0, 1, 0)), sequence=5))
        full = live.until("frame", timeout=20, accept=lambda f: f.camera_sequence == 5 and f.refined)
        mean = live.until("frame", timeout=20, accept=lambda f: f.camera_sequence == 5)
        assert mean.refined and mean.image != full.image
        live.send(camera=spb.CameraUpdate(camera=camera((300, 60, 40), CT_CENTRE, (0, 1, 0)), sequence=6))
        full = live.until("frame", timeout=20, accept=lambda f: f.camera_sequence == 6 and f.refined)
        live.send(camera=spb.CameraUpdate(camera=camera((40, 300, 60), CT_CENTRE, (0, 1, 0)), sequence=7))
        seen = []
        while not seen or seen[-1].camera_sequence != 7 or not seen[-1].refined:
            seen.append(live.until("frame", timeout=20))
        assert all(f.camera_sequence == 7 for f in seen), [(f.camera_sequence, f.refined) for f in seen]
    finally:
        live.close()


def test_a_viewport_too_large_to_accumulate_ends_at_its_full_frame(tmp_path):
    # Before: the mean of 4 frames of a large viewport passed the cluster's sample limit, and the
    # client got a too_large error after its refined frame (the frog at 3840x2160, DPR 2).
    from test_cluster import Cluster
    cluster = Cluster(tmp_path, workers=1, extra=("--max-frame-samples", "6e7"))  # 1 frame, not 4
    gateway = Gateway(tmp_path, cluster.url, cluster.data)
    live = Live(gateway.ws_url)
    try:
        live.hello(width=320, height=240)
        live.send(camera=spb.CameraUpdate(camera=camera((40, 60, 300), CT_CENTRE, (0, 1, 0)), sequence=5))
        live.until("frame", timeout=20, accept=lambda f: f.camera_sequence == 5 and f.refined)
        after = []
        with contextlib.suppress(TimeoutError):
            while True:
                after.append(live.recv(timeout=3).WhichOneof("body"))
        assert "error" not in after, after
    finally:
        live.close()
        gateway.stop()
        cluster.stop()


def test_a_still_too_large_to_accumulate_averages_as_many_frames_as_fit(tmp_path):
    # Before: the session gave the accumulation up at the first TOO_LARGE, though the mean of
    # fewer jittered frames would have fitted the cluster's sample limit.
    from gateway_inprocess import gateway
    from test_features import next_message
    with gateway(tmp_path) as (client, cluster):
        accumulated = lambda: [r["accumulate"] for r in cluster.requests if r["accumulate"] > 1]
        for limit in (2, 1):  # 1: no mean fits, and the full frame on screen stays
            cluster.max_accumulate = limit
            cluster.requests.clear()
            with client.websocket_connect("/ws") as ws:
                ws.send_bytes(spb.ClientMessage(hello=spb.Hello(dataset="ct", width=32, height=24)).SerializeToString())
                deadline = time.time() + 10
                while accumulated() != [4, 2]:  # refused, then half as many
                    assert time.time() < deadline, accumulated()
                    time.sleep(0.01)
                time.sleep(0.2)
                assert accumulated() == [4, 2]  # and no more asked
                refined = 0
                while refined < (2 if limit > 1 else 1):  # the full frame, then the mean of 2
                    refined += next_message(ws, "frame").refined


def test_a_camera_moving_again_is_rendered_while_the_accumulation_yields(tmp_path):
    # Before: the session waited for its still scene's accumulation (4 full frames, a second at
    # 1920x1080) before asking for the next moving frame. Now the moving frame is asked for at
    # once, and the accumulation yields (the cluster ends it after its current jittered frame);
    # a snapshot's accumulation does not.
    from gateway_inprocess import gateway
    from test_features import next_message
    with gateway(tmp_path) as (client, cluster):
        cluster.accumulations.clear()  # accumulated frames are held
        with client.websocket_connect("/ws") as ws:
            try:
                hello = spb.Hello(dataset="ct", width=32, height=24)
                ws.send_bytes(spb.ClientMessage(hello=hello).SerializeToString())
                while not next_message(ws, "frame").refined:
                    pass
                deadline = time.time() + 10
                while not any(r["accumulate"] > 1 for r in cluster.requests):
                    assert time.time() < deadline, cluster.requests
                    time.sleep(0.01)
                held = [r for r in cluster.requests if r["accumulate"] > 1]
                assert len(held) == 1 and held[0]["yields"]
                mine = lambda: [r for r in cluster.requests if r["session"] == held[0]["session"]]  # noqa: E731
                asked = len(mine())
                moving = spb.CameraUpdate(camera=camera((40, 60, 30), (6, 5, 6), (0, 1, 0)),
                                          sequence=9, moving=True)
                ws.send_bytes(spb.ClientMessage(camera=moving).SerializeToString())
                deadline = time.time() + 10
                while len(mine()) == asked:  # asked for while the accumulation is held
                    assert time.time() < deadline, "no moving frame asked for while accumulating"
                    time.sleep(0.01)
                assert [r["accumulate"] for r in mine()[asked:]] == [1]
                frame = next_message(ws, "frame")
                assert frame.camera_sequence == 9 and not frame.refined
            finally:
                cluster.accumulations.set()  # the held frame ends, and the session with it
        r = client.post("/api/v1/datasets/ct/snapshot", json={
            "camera": {"eye": [40, 60, 30], "center": [6, 5, 6], "up": [0, 1, 0]}, "accumulate": 2,
            "width": 16, "height": 12})
        assert r.status_code == 200, r.text
    assert not cluster.requests[-1]["yields"] and cluster.requests[-1]["accumulate"] == 2


def test_a_stop_teaches_the_session_what_its_moving_rung_looks_like(gw):
    # Before: a rung's quality was the MRIs' order, never what this dataset's stills said of it.
    live = Live(gw.ws_url)
    try:
        live.hello(width=320, height=240)
        eye = (40, 60, 300)
        for seq in range(1, 6):
            live.send(camera=spb.CameraUpdate(camera=camera(eye, CT_CENTRE, (0, 1, 0)), sequence=seq,
                                              moving=True))
            live.until("frame", timeout=20, accept=lambda f, seq=seq: f.camera_sequence == seq)
            eye = (eye[0] + 8, eye[1], eye[2])
        live.send(camera=spb.CameraUpdate(camera=camera((eye[0] - 8, *eye[1:]), CT_CENTRE, (0, 1, 0)),
                                          sequence=6, moving=False))
        live.until("frame", timeout=20, accept=lambda f: f.camera_sequence == 6 and f.refined)
        deadline, learned = time.time() + 10, []
        while not learned and time.time() < deadline:
            learned = [float(line.split()[-1]) for line in gw.get("/metrics").text.splitlines()
                       if line.startswith('rendasunder_rung_psnr_db{dataset="ct"')]
            time.sleep(0.2)
        assert learned and all(20 < db <= 99 for db in learned), learned
    finally:
        live.close()


def test_a_burst_drops_extra_messages_but_not_the_last_camera(gw):
    live = Live(gw.ws_url)
    try:
        live.hello(width=64, height=48)
        stick = spb.ClientMessage(joystick=spb.Joystick()).SerializeToString()
        for _ in range(1000):  # beyond 400 a second: the rest of the second is coalesced
            live.ws.send(stick)
        live.send(camera=spb.CameraUpdate(camera=camera((40, 60, 300), CT_CENTRE, (0, 1, 0)), sequence=77))
        f = live.until("frame", timeout=20, accept=lambda f: f.camera_sequence == 77 and f.refined)
        assert f.camera.eye.z == pytest.approx(300)
        time.sleep(1.1)  # the rest of the burst's second drops everything but cameras
        live.send(ping=spb.Ping(client_time_ms=1))  # and one burst does not close the session
        assert live.until("pong", timeout=10).client_time_ms == 1
    finally:
        live.close()


def test_joystick_flies_the_camera(gw):
    live = Live(gw.ws_url)
    try:
        info = live.hello(width=64, height=48)
        start = info.camera.eye
        live.send(joystick=spb.Joystick(forward=1.0))
        time.sleep(0.8)
        live.send(joystick=spb.Joystick())
        time.sleep(0.3)
        f = live.until("frame", accept=lambda f: f.refined and f.camera.eye != start)
        moved = math.dist((f.camera.eye.x, f.camera.eye.y, f.camera.eye.z), (start.x, start.y, start.z))
        assert moved > 5  # a tenth of the diagonal a second, for most of 0.8 s
    finally:
        live.close()


# -- flight paths -------------------------------------------------------------------------------

def orbit_keyframes(n, seconds):
    out = []
    for i in range(n):
        az = 2 * math.pi * i / n
        eye = [CT_CENTRE[0] + 400 * math.sin(az), CT_CENTRE[1], CT_CENTRE[2] + 400 * math.cos(az)]
        out.append({"t": seconds * i / (n - 1), "camera": {"eye": eye, "center": list(CT_CENTRE),
                                                           "up": [0, 1, 0], "fov": 30}})
    return out


def test_flight_paths_are_saved_and_survive_a_gateway_restart(stack):
    cluster, gw = stack
    listing = gw.get("/api/v1/flightpaths").json()["flightpaths"]
    builtin = {p["id"]: p for p in listing if p["builtin"]}
    assert {"axisorbit", "typicalview"} <= set(builtin) and builtin["axisorbit"]["frames"] == 132
    placed = gw.get("/api/v1/flightpaths/typicalview?dataset=ct").json()
    assert placed["space"] == "world" and len(placed["keyframes"]) == 150
    made = gw.post("/api/v1/flightpaths", json={"name": "round the head", "dataset": "ct",
                                                "keyframes": orbit_keyframes(5, 2.0)})
    assert made.status_code == 201, made.text
    pid = made.json()["id"]
    assert httpx.patch(f"{gw.url}/api/v1/flightpaths/{pid}", json={"name": "renamed"}).json()["name"] == "renamed"
    gw.stop()
    gw.start()
    kept = gw.get(f"/api/v1/flightpaths/{pid}").json()
    assert kept["name"] == "renamed" and len(kept["keyframes"]) == 5 and kept["duration"] == 2.0
    assert httpx.delete(f"{gw.url}/api/v1/flightpaths/{pid}").status_code == 204
    assert gw.get(f"/api/v1/flightpaths/{pid}").status_code == 404


def test_playback_delivers_frames_along_the_path(gw):
    pid = gw.post("/api/v1/flightpaths", json={"name": "p", "keyframes": orbit_keyframes(5, 2.0)}).json()["id"]
    live = Live(gw.ws_url)
    try:
        live.hello(width=96, height=72)
        A = spb.FlightPathControl
        # Frame-exact: one full frame every 1/fps of path time, 0 to 2 s at 4 fps = 9 frames.
        live.send(flight_path=A(action=A.ACTION_PLAY, path=pid, frame_exact=True, fps=4, time_s=0))
        times = []
        while len(times) < 9:
            f = live.until("frame", timeout=30, accept=lambda f: f.HasField("playback") and f.playback.frame_exact)
            if not times or f.playback.time_s != times[-1]:
                times.append(round(f.playback.time_s, 6))
        assert times == [0, 0.25, 0.5, 0.75, 1.0, 1.25, 1.5, 1.75, 2.0]
        # The camera at a keyframe time is the keyframe.
        k = orbit_keyframes(5, 2.0)[2]["camera"]["eye"]
        # Wall clock, looping, at double speed: frames along the path, time wrapping round.
        live.send(flight_path=A(action=A.ACTION_PLAY, path=pid, loop=True, speed=2, time_s=0))
        seen = []
        deadline = time.time() + 4
        while time.time() < deadline:
            f = live.until("frame", timeout=10, accept=lambda f: f.HasField("playback") and not f.playback.frame_exact)
            seen.append(f.playback.time_s)
        assert len(seen) >= 5 and any(b < a for a, b in zip(seen, seen[1:]))  # looped
        live.send(flight_path=A(action=A.ACTION_SEEK, time_s=1.0))
        live.send(flight_path=A(action=A.ACTION_PAUSE))
        state = live.until("playback", accept=lambda p: not p.playing)
        assert state.time_s == pytest.approx(1.0, abs=0.2)
        live.send(flight_path=A(action=A.ACTION_PLAY, time_s=1.0, frame_exact=True, fps=1))
        f = live.until("frame", accept=lambda f: f.HasField("playback") and f.playback.frame_exact and f.playback.time_s == 1.0)
        assert (f.camera.eye.x, f.camera.eye.y, f.camera.eye.z) == pytest.approx(tuple(k), abs=1e-3)
        live.send(flight_path=A(action=A.ACTION_STOP))
        assert live.until("playback").path == pid
    finally:
        live.close()


def test_an_offline_render_gives_a_zip_and_a_playable_mp4(gw, tmp_path):
    pid = gw.post("/api/v1/flightpaths", json={"name": "short", "keyframes": orbit_keyframes(3, 1.0)}).json()["id"]
    job = gw.post("/api/v1/jobs", json={"path": pid, "dataset": "ct", "width": 96, "height": 72, "fps": 6})
    assert job.status_code == 201, job.text
    jid, total = job.json()["id"], job.json()["total"]
    assert total == 7
    deadline = time.time() + 120
    while (state := gw.get(f"/api/v1/jobs/{jid}").json())["status"] not in ("done", "failed"):
        assert time.time() < deadline, state
        time.sleep(0.3)
    assert state["status"] == "done" and state["done"] == 7, state
    z = tmp_path / "frames.zip"
    z.write_bytes(gw.get(state["zip"]).content)
    with zipfile.ZipFile(z) as f:
        names = sorted(f.namelist())
        assert names == [f"{i:05d}.png" for i in range(7)]
        assert png_pixels(f.read(names[0]))[:2] == (96, 72)
    mp4 = tmp_path / "video.mp4"
    mp4.write_bytes(gw.get(state["mp4"]).content)
    import imageio_ffmpeg
    probe = subprocess.run([imageio_ffmpeg.get_ffmpeg_exe(), "-v", "error", "-i", str(mp4), "-f", "null", "-"],
                           capture_output=True, text=True)
    assert probe.returncode == 0, probe.stderr
    frames, _ = imageio_ffmpeg.count_frames_and_secs(str(mp4))
    assert frames == 7


def test_a_render_job_can_be_cancelled(gw):
    job = gw.post("/api/v1/jobs", json={"path": "axisorbit", "dataset": "ct", "width": 320, "height": 240}).json()
    r = httpx.post(f"{gw.url}/api/v1/jobs/{job['id']}/cancel").json()
    assert r["status"] == "cancelled"
    time.sleep(1)
    after = gw.get(f"/api/v1/jobs/{job['id']}").json()
    assert after["status"] == "cancelled" and after["done"] < after["total"]
    assert gw.get(f"/api/v1/jobs/{job['id']}/video.mp4").json()["error"]["code"] == "conflict"


# -- many sessions --------------------------------------------------------------------------------

def test_sixteen_sessions_are_served_fairly(gw):
    counts = [0] * 16
    errors = []

    def run(i):
        try:
            live = Live(gw.ws_url)
            live.hello(width=160, height=120)
            end = time.time() + 20
            seq = 0
            while time.time() < end:
                seq += 1
                az = math.radians(seq * 5 + i * 20)
                eye = (CT_CENTRE[0] + 400 * math.sin(az), CT_CENTRE[1], CT_CENTRE[2] + 400 * math.cos(az))
                live.send(camera=spb.CameraUpdate(camera=camera(eye, CT_CENTRE, (0, 1, 0)), moving=True, sequence=seq))
                try:
                    while True:
                        if live.recv(timeout=0.05).WhichOneof("body") == "frame":
                            counts[i] += 1
                except TimeoutError:
                    pass
            live.close()
        except Exception as e:  # noqa: BLE001 - reported below
            errors.append(repr(e))

    threads = [threading.Thread(target=run, args=(i,)) for i in range(16)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors, errors
    mean = sum(counts) / len(counts)
    print(f"frames per session in 20 s: {counts} (mean {mean:.1f})")
    assert min(counts) > 0 and min(counts) >= mean / 3, counts


# -- faults, security ---------------------------------------------------------------------------

def test_a_session_recovers_from_a_coordinator_restart(tmp_path):
    c = SplitCluster(tmp_path)
    gw = Gateway(tmp_path, c.url, c.data)
    live = Live(gw.ws_url)
    try:
        live.hello(width=96, height=72)
        live.until("frame", accept=lambda f: f.refined)
        c.kill_coordinator()
        live.send(camera=spb.CameraUpdate(camera=camera((40, 60, 300), CT_CENTRE, (0, 1, 0)), sequence=1))
        err = live.until("error", timeout=30)
        assert err.code == rpb.ERROR_CODE_UNAVAILABLE
        r = gw.get("/api/v1/datasets/ct/snapshot?width=32&height=24")
        assert r.status_code == 503 and r.headers["retry-after"] == "1"
        assert r.json()["error"]["code"] == "unavailable"
        c.start_coordinator()
        # No new hello, no reconnect by hand: the frame for the last camera arrives.
        f = live.until("frame", timeout=30, accept=lambda f: f.camera_sequence == 1 and f.refined)
        assert f.image[:2] == b"\xff\xd8"
    finally:
        live.close()
        gw.stop()
        c.stop()


def test_no_cluster_is_503_and_not_ready(tmp_path):
    data = tmp_path / "data"
    data.mkdir()
    (data / "ct").symlink_to(ct_head())
    gw = Gateway(tmp_path, f"tcp://127.0.0.1:{free_port()}", data, wait_ready=False)
    try:
        r = gw.get("/readyz")
        assert r.status_code == 503 and r.json()["ready"] is False and r.json()["reason"]
        r = gw.get("/api/v1/datasets/ct/snapshot")
        assert r.status_code == 503 and r.headers["retry-after"] == "1"
        assert r.json()["error"]["code"] == "unavailable"
    finally:
        gw.stop()


def test_a_bearer_token_guards_rest_and_websocket(stack, tmp_path):
    cluster, _ = stack
    gw = Gateway(tmp_path, cluster.url, cluster.data, env={"RENDASUNDER_TOKEN": "s3cret"})
    try:
        assert gw.get("/api/v1/datasets").status_code == 401
        assert gw.get("/api/v1/datasets", headers={"Authorization": "Bearer wrong"}).status_code == 401
        assert gw.get("/api/v1/datasets").json()["error"]["code"] == "unauthorized"
        assert gw.get("/api/v1/datasets", headers={"Authorization": "Bearer s3cret"}).status_code == 200
        assert gw.get("/healthz").status_code == 200
        with pytest.raises(Exception):
            Live(gw.ws_url).hello()
        live = Live(gw.ws_url + "?token=s3cret")
        assert live.hello(width=32, height=24).dataset.id == "ct"
        live.close()
        # CORS: no origins but the gateway's own by default.
        r = httpx.options(gw.url + "/api/v1/datasets", headers={
            "Origin": "http://evil.example", "Access-Control-Request-Method": "GET"})
        assert "access-control-allow-origin" not in r.headers
    finally:
        gw.stop()


def test_the_gateway_speaks_curve_with_the_key_and_is_kept_out_without(tmp_path):
    key = tmp_path / "cluster.key"
    subprocess.run([str(BIN / "rendasunder-keygen"), str(key)], check=True, capture_output=True)
    cluster = Cluster(tmp_path, workers=2, renders=False, curve_key=key)
    with_key = without = None
    try:
        with_key = Gateway(tmp_path, cluster.url, cluster.data, env={"RENDASUNDER_CURVE_KEY": str(key)})
        r = with_key.get("/api/v1/datasets/ct/snapshot?width=48&height=36")
        assert r.status_code == 200 and r.content[:4] == b"\x89PNG"
        without = Gateway(tmp_path, cluster.url, cluster.data, wait_ready=False)
        r = without.get("/api/v1/datasets/ct/snapshot?width=48&height=36")
        assert r.status_code == 503 and r.json()["error"]["code"] == "unavailable"
        assert without.get("/readyz").status_code == 503
    finally:
        for g in (with_key, without):
            if g:
                g.stop()
        cluster.stop()


def test_a_foreign_origin_is_refused_on_the_websocket(stack):
    _, gw = stack
    from websockets.exceptions import InvalidStatus, ConnectionClosed
    with pytest.raises((InvalidStatus, ConnectionClosed)):
        live = Live(gw.ws_url, origin="http://evil.example")
        live.send(hello=spb.Hello(dataset="ct", width=8, height=8))
        live.recv(timeout=5)
    live = Live(gw.ws_url, origin=gw.url)  # the gateway's own page
    live.send(hello=spb.Hello(dataset="ct", width=8, height=8))
    assert live.recv().WhichOneof("body") == "session_info"
    live.close()


def test_a_costly_snapshot_is_refused_and_a_small_one_served(stack):
    # Before: 4096x4096 MIP at step 0.01 (~10^12 samples) held the cluster, and a 64x64 snapshot
    # beside it waited 10 s for a 503. Now it is priced before it is planned, and refused.
    _, gw = stack
    costly = gw.get("/api/v1/datasets/ct/snapshot", params={
        "width": 4096, "height": 4096, "step": 0.01, "mode": "mip", "format": "png"})
    assert costly.status_code == 413, costly.text
    assert costly.json()["error"]["code"] == "too_large" and "samples" in costly.json()["error"]["message"]
    small = gw.get("/api/v1/datasets/ct/snapshot", params={"width": 64, "height": 64})
    assert small.status_code == 200


def test_a_small_snapshot_is_served_between_the_strips_of_a_costly_one(stack):
    # Before: a snapshot under the cost limit held the whole cluster until it was done, and a
    # 64x64 snapshot asked for beside it waited behind it. Now the costly one goes in strips of
    # rows and the small one is served between two of them.
    _, gw = stack
    done = []

    def costly():
        r = gw.get("/api/v1/datasets/ct/snapshot", params={"width": 3072, "height": 3072, "step": 0.5})
        done.append(("costly", r.status_code, r.headers.get("X-Render-Ms")))

    thread = threading.Thread(target=costly)
    thread.start()
    time.sleep(0.5)  # its first strips are under way: it takes seconds
    small = gw.get("/api/v1/datasets/ct/snapshot", params={"width": 64, "height": 64})
    done.append(("small", small.status_code, small.headers.get("X-Render-Ms")))
    thread.join()
    assert [(who, status) for who, status, _ in done] == [("small", 200), ("costly", 200)], done


def test_an_accumulated_snapshot_converges_to_a_finer_step(stack):
    # The mean of jittered frames: the CT head's sampling grain averaged away, closer to a step of
    # 1/8 than one frame at step 1 (issue 18, item 7).
    _, gw = stack
    view = {"width": 200, "height": 150, "tf": "bone"}

    def snap(**extra):
        r = gw.get("/api/v1/datasets/ct/snapshot", params={**view, **extra})
        assert r.status_code == 200, r.text
        return png_pixels(r.content)[2]

    fine, one, mean = snap(step=0.125), snap(), snap(accumulate=8)

    def footprint_psnr(a, b):
        lit = [i for i in range(0, len(a), 3) if any(a[i:i + 3]) or any(b[i:i + 3])]
        mse = sum((a[i + c] - b[i + c]) ** 2 for i in lit for c in range(3)) / (3 * len(lit))
        return 10 * math.log10(255 ** 2 / mse)

    assert footprint_psnr(fine, mean) > footprint_psnr(fine, one) + 2
    for bad in (0, 65, "x"):
        r = gw.get("/api/v1/datasets/ct/snapshot", params={**view, "accumulate": bad})
        assert r.status_code in (400, 422) and "accumulate" in r.text, r.text


def test_a_request_for_another_host_name_is_refused(stack):
    # DNS rebinding: a page at evil.example whose name comes to resolve to 127.0.0.1 reaches a
    # loopback gateway under its own name. Before: it was answered like any other request.
    _, gw = stack
    assert httpx.get(gw.url + "/api/v1/datasets", headers={"host": f"evil.example:{gw.port}"}).status_code == 400
    for host in (f"127.0.0.1:{gw.port}", f"localhost:{gw.port}"):
        assert httpx.get(gw.url + "/api/v1/datasets", headers={"host": host}).status_code == 200


def test_a_public_address_needs_a_token(tmp_path):
    # Before: `--host 0.0.0.0` served everyone on the network with no token at all.
    env = {**os.environ, "RENDASUNDER_TOKEN": "", "RENDASUNDER_DB": str(tmp_path / "db.sqlite3")}
    run = [sys.executable, "-m", "gateway", "--host", "0.0.0.0", "--port", str(free_port())]
    r = subprocess.run(run, cwd=ROOT / "server", env=env, capture_output=True, text=True, timeout=60)
    assert r.returncode != 0 and "refusing to serve 0.0.0.0 without a token" in r.stderr
    for extra_env, extra in (({"RENDASUNDER_TOKEN": "s3cret"}, []), ({}, ["--insecure"])):
        p = subprocess.Popen(run + extra, cwd=ROOT / "server", env={**env, **extra_env},
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            url = f"http://127.0.0.1:{run[-1]}/healthz"
            for _ in range(100):
                try:
                    if httpx.get(url, timeout=1).status_code == 200:
                        break
                except httpx.HTTPError:
                    time.sleep(0.2)
            else:
                raise AssertionError(f"the gateway did not come up with {extra_env or extra}")
        finally:
            p.terminate()
            p.wait(timeout=10)

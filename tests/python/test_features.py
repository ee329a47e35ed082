"""Gradient opacity, the clip box and the tricubic filter at every door: the JSON the REST routes,
the jobs and the live sessions accept and refuse (in process, with a fake cluster), and pictures
through a real cluster that equal the one-process CLI's."""
from __future__ import annotations

import json
import subprocess

import pytest

from gateway_harness import CAM, CT_CENTRE, cluster_and_gateway, rpb, spb
from gateway_inprocess import gateway
from test_cluster import BIN, ENV, ONE_PROCESS

SNAPSHOT = "/api/v1/datasets/ct/snapshot"
TF = {"opacity": [[0, 0], [70, 0], [120, 0.3], [255, 0.8]], "color": [[0, 1, 1, 1], [255, 1, 0.8, 0.6]]}
FACES = {**TF, "gradient_opacity": [[0, 0], [20, 0.1], [60, 1]]}
BOX = {"min": [40, 60, 20], "max": [200, 180, 120]}


# -- the JSON, in process -------------------------------------------------------------------------

@pytest.fixture(scope="module")
def app(tmp_path_factory):
    with gateway(tmp_path_factory.mktemp("features")) as (client, cluster):
        yield client, cluster


def test_gradient_opacity_reaches_the_cluster(app):
    client, cluster = app
    r = client.post(SNAPSHOT, json={"camera": CAM, "tf": FACES})
    assert r.status_code == 200, r.text
    tf = cluster.requests[-1]["tf"].body
    assert [v for g in tf.gradient_opacity for v in (g.magnitude, g.factor)] == pytest.approx([0, 0, 20, 0.1, 60, 1])
    # Without it, none; and the two are different transfer functions.
    plain = client.post(SNAPSHOT, json={"camera": CAM, "tf": TF})
    assert plain.status_code == 200 and not cluster.requests[-1]["tf"].body.gradient_opacity
    assert plain.content != r.content


def test_a_clip_box_reaches_the_cluster_beside_the_clip_plane(app):
    client, cluster = app
    r = client.post(SNAPSHOT, json={"camera": CAM, "clip_box": BOX, "clip": {"normal": [0, 0, 1], "offset": 90}})
    assert r.status_code == 200, r.text
    s = cluster.requests[-1]["settings"]
    assert s.HasField("clip_box") and s.clip.normal.z == 1
    assert [s.clip_box.min.x, s.clip_box.min.y, s.clip_box.min.z] == BOX["min"]
    assert [s.clip_box.max.x, s.clip_box.max.y, s.clip_box.max.z] == BOX["max"]
    client.post(SNAPSHOT, json={"camera": CAM})
    assert not cluster.requests[-1]["settings"].HasField("clip_box")


def test_the_filter_reaches_the_cluster_and_a_bad_one_is_refused(app):
    client, cluster = app
    assert client.get(SNAPSHOT + "?filter=tricubic").status_code == 200
    assert cluster.requests[-1]["settings"].filter == rpb.FILTER_TRICUBIC
    r = client.post(SNAPSHOT, json={"camera": CAM, "filter": "tricubic"})
    assert r.status_code == 200, r.text
    assert cluster.requests[-1]["settings"].filter == rpb.FILTER_TRICUBIC
    client.post(SNAPSHOT, json={"camera": CAM})
    assert cluster.requests[-1]["settings"].filter == rpb.FILTER_LINEAR
    bad = client.get(SNAPSHOT + "?filter=cubic")
    assert bad.status_code == 400
    assert bad.json()["error"]["message"] == "filter must be one of linear, tricubic, not 'cubic'"
    for url, body in ((SNAPSHOT, {"camera": CAM, "filter": "nearest"}),
                      ("/api/v1/jobs", {"path": "axisorbit", "settings": {"filter": "nearest"}})):
        r = client.post(url, json=body)
        assert r.status_code == 400 and "filter" in r.json()["error"]["message"], r.text


BAD_TF = {
    "not a list": ({**TF, "gradient_opacity": 3}, "gradient_opacity"),
    "three numbers": ({**TF, "gradient_opacity": [[0, 1, 2]]}, "gradient_opacity points must be"),
    "a string": ({**TF, "gradient_opacity": [["a", 1]]}, "gradient_opacity points must be"),
    "unsorted": ({**TF, "gradient_opacity": [[5, 0], [1, 1]]}, "sorted by magnitude"),
    "negative": ({**TF, "gradient_opacity": [[-1, 0]]}, "must not be negative"),
    "factor above 1": ({**TF, "gradient_opacity": [[0, 1.5]]}, "within [0, 1]"),
    "infinite": ({**TF, "gradient_opacity": [[1e300, 1]]}, "finite"),
}
BAD_BOX = {
    "min above max": ({"min": [5, 0, 0], "max": [1, 1, 1]}, "min must not exceed max (axis x"),
    "beyond floats": ({"min": [0, 0, -1e300], "max": [1, 1, 1]}, "finite"),
    "two numbers": ({"min": [0, 0], "max": [1, 1, 1]}, "clip_box.min"),
    "no max": ({"min": [0, 0, 0]}, "clip_box.max"),
    "not numbers": ({"min": ["a", 0, 0], "max": [1, 1, 1]}, "clip_box.min"),
}


@pytest.mark.parametrize("name", BAD_TF)
def test_bad_gradient_opacity_is_refused_by_rest_and_jobs(app, name):
    client, _ = app
    tf, words = BAD_TF[name]
    for url, body in ((SNAPSHOT, {"camera": CAM, "tf": tf}), ("/api/v1/jobs", {"path": "axisorbit", "tf": tf})):
        r = client.post(url, json=body)
        assert r.status_code == 400, r.text
        assert r.json()["error"]["code"] == "invalid_request" and words in r.json()["error"]["message"]


@pytest.mark.parametrize("name", BAD_BOX)
def test_bad_clip_boxes_are_refused_by_rest_and_jobs(app, name):
    client, _ = app
    box, words = BAD_BOX[name]
    for url, body in ((SNAPSHOT, {"camera": CAM, "clip_box": box}),
                      ("/api/v1/jobs", {"path": "axisorbit", "settings": {"clip_box": box}})):
        r = client.post(url, json=body)
        assert r.status_code == 400, r.text
        assert r.json()["error"]["code"] == "invalid_request" and words in r.json()["error"]["message"]


def test_a_job_keeps_its_clip_box(app):
    client, _ = app
    r = client.post("/api/v1/jobs", json={"path": "axisorbit", "width": 32, "height": 24, "fps": 1,
                                          "tf": FACES, "settings": {"clip_box": BOX}})
    assert r.status_code == 201, r.text
    job = client.get(f"/api/v1/jobs/{r.json()['id']}").json()
    assert job["settings"]["clip_box"] == BOX
    client.post(f"/api/v1/jobs/{r.json()['id']}/cancel")


def next_message(ws, kind):
    m = spb.ServerMessage()
    while True:
        m.ParseFromString(ws.receive_bytes())
        if m.WhichOneof("body") == kind:
            return getattr(m, kind)


def until_rendered(ws, cluster, accept, frames=20):
    """Frames until the cluster was asked for one that `accept` takes (a frame under way when a
    change came may still show the scene before it)."""
    for _ in range(frames):
        next_message(ws, "frame")
        if accept(cluster.requests[-1]):
            return
    raise AssertionError("the change never reached the cluster")


def box(lo, hi) -> rpb.ClipBox:
    return rpb.ClipBox(min=rpb.Vec3(x=lo[0], y=lo[1], z=lo[2]), max=rpb.Vec3(x=hi[0], y=hi[1], z=hi[2]))


def test_a_session_takes_a_clip_box_and_gradient_opacity(app):
    client, cluster = app
    with client.websocket_connect("/ws") as ws:
        ws.send_bytes(spb.ClientMessage(hello=spb.Hello(dataset="ct", width=32, height=24)).SerializeToString())
        next_message(ws, "frame")
        ws.send_bytes(spb.ClientMessage(settings=spb.SessionSettings(clip_box=box(BOX["min"], BOX["max"]))).SerializeToString())
        until_rendered(ws, cluster, lambda r: r["settings"].clip_box.max.y == 180)
        body = rpb.TransferFunction(gradient_opacity=[rpb.TransferFunction.GradientPoint(magnitude=9, factor=0.5)])
        body.opacity.add(value=0, alpha=0.5)
        body.color.add(value=0, r=1, g=1, b=1)
        ws.send_bytes(spb.ClientMessage(transfer_function=spb.TransferFunctionChange(body=body)).SerializeToString())
        until_rendered(ws, cluster, lambda r: [(g.magnitude, g.factor) for g in r["tf"].body.gradient_opacity] == [(9, 0.5)])
        # All corners zero: no box from now on.
        ws.send_bytes(spb.ClientMessage(settings=spb.SessionSettings(clip_box=box([0] * 3, [0] * 3))).SerializeToString())
        until_rendered(ws, cluster, lambda r: not r["settings"].HasField("clip_box"))
        for lo, hi, words in (([5, 0, 0], [1, 1, 1], "min must not exceed max"),
                              ([0, 0, float("nan")], [1, 1, 1], "finite")):
            ws.send_bytes(spb.ClientMessage(settings=spb.SessionSettings(clip_box=box(lo, hi))).SerializeToString())
            err = next_message(ws, "error")
            assert err.code == rpb.ERROR_CODE_INVALID_REQUEST and words in err.message
        body.gradient_opacity[0].factor = 2
        ws.send_bytes(spb.ClientMessage(transfer_function=spb.TransferFunctionChange(body=body)).SerializeToString())
        err = next_message(ws, "error")
        assert err.code == rpb.ERROR_CODE_INVALID_REQUEST and "gradient_opacity" in err.message


# -- pictures through a real cluster ---------------------------------------------------------------

@pytest.fixture(scope="module")
def stack(tmp_path_factory):
    with cluster_and_gateway(tmp_path_factory.mktemp("features_stack"), workers=2) as s:
        yield s


def one_process(cluster, out, *args) -> bytes:
    """The CLI's picture, rendered in its own process from the dataset's files."""
    subprocess.run([str(BIN / "rendasunder-render"), "--meta", str(cluster.data / "ct" / "meta.json"),
                    *ONE_PROCESS, "--out", str(out), *map(str, args)], check=True, env=ENV, timeout=120)
    return out.read_bytes()


def test_features_through_the_cluster_equal_the_one_process_render(stack, tmp_path):
    from test_gateway import assert_same_picture, png_pixels
    cluster, gw = stack
    eye = [330, 560, 150]
    body = {"camera": {"eye": eye, "center": list(CT_CENTRE), "up": [0, 0, 1]},
            "width": 160, "height": 120, "format": "png", "tf": TF}
    cli = ["--eye", *eye, "--center", *CT_CENTRE, "--up", 0, 0, 1, "--size", "160x120"]
    (tmp_path / "tf.json").write_text(json.dumps(TF))
    (tmp_path / "faces.json").write_text(json.dumps(FACES))
    plain = gw.post(SNAPSHOT, json=body)
    assert plain.status_code == 200, plain.text
    faces = gw.post(SNAPSHOT, json={**body, "tf": FACES, "shading": True})
    assert faces.status_code == 200, faces.text
    assert_same_picture(faces.content, one_process(cluster, tmp_path / "faces.png", *cli, "--shading",
                                                   "--tf", tmp_path / "faces.json"))
    boxed = gw.post(SNAPSHOT, json={**body, "clip_box": BOX, "clip": {"normal": [0, 1, 0], "offset": 150}})
    assert boxed.status_code == 200, boxed.text
    assert_same_picture(boxed.content, one_process(
        cluster, tmp_path / "boxed.png", *cli, "--tf", tmp_path / "tf.json",
        "--clip-box", *BOX["min"], *BOX["max"], "--clip", 0, 1, 0, 150))
    smooth = gw.post(SNAPSHOT, json={**body, "filter": "tricubic", "shading": True})
    assert smooth.status_code == 200, smooth.text
    assert_same_picture(smooth.content, one_process(cluster, tmp_path / "smooth.png", *cli, "--shading",
                                                    "--tf", tmp_path / "tf.json", "--filter", "tricubic"))
    for other in (faces, boxed, smooth):
        assert png_pixels(other.content) != png_pixels(plain.content)
    # A box the gateway passes but the core finds absurd: refused with the core's words.
    far = gw.post(SNAPSHOT, json={**body, "clip_box": {"min": [0, 0, 0], "max": [1e20, 1, 1]}})
    assert far.status_code == 400 and "clip box" in far.json()["error"]["message"], far.text


def test_the_cli_refuses_bad_clip_boxes_and_counts_clipped_bricks(stack, tmp_path):
    cluster, _ = stack
    meta = str(cluster.data / "ct" / "meta.json")
    base = [str(BIN / "rendasunder-render"), "--meta", meta, "--size", "32x24", "--out", str(tmp_path / "x.png")]
    for box, words in ((["0", "0", "0", "-1", "1", "1"], "min must not exceed max"),
                       (["0", "0", "nan", "1", "1", "1"], "finite"), (["0", "0", "0", "1", "1"], "")):
        r = subprocess.run(base + ["--clip-box", *box], capture_output=True, text=True, env=ENV)
        assert r.returncode == 2 and "--clip-box" in r.stderr and words in r.stderr, r.stderr
    r = subprocess.run(base + ["--filter", "cubic"], capture_output=True, text=True, env=ENV)
    assert r.returncode == 2 and "unknown filter 'cubic' (linear, tricubic)" in r.stderr, r.stderr
    r = subprocess.run(base + ["--stats", "--clip-box", *map(str, (0, 0, 0, 122, 245, 161))], capture_output=True,
                       text=True, env=ENV, check=True)
    stats = json.loads(r.stdout.splitlines()[-1])
    # Half the head along x: about half its bricks are left out (those straddling the cut stay).
    total = stats["bricks_rendered"] + stats["bricks_skipped"] + stats["bricks_clipped"] + stats["bricks_culled"]
    assert 0.3 * total < stats["bricks_clipped"] <= 0.5 * total

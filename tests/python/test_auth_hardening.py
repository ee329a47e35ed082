"""The bearer token and the unauthenticated doors (issue 16, item 4), in this process: the token
only in the Authorization header on REST (`?token=` on /ws alone), and /readyz saying no more than
a load balancer needs to whoever has not shown the token."""
from __future__ import annotations

import time

import pytest
from fastapi.testclient import TestClient
from starlette.websockets import WebSocketDisconnect

from gateway_harness import free_port, spb
from gateway_inprocess import config, create_app, gateway

TOKEN = "s3cret"
HEADER = {"Authorization": f"Bearer {TOKEN}"}


def probed(client: TestClient) -> None:
    """Returns once the readiness probe has tried at least once."""
    service, deadline = client.app.state.service, time.time() + 10
    while not service.ready and service.ready_reason == "starting" and time.time() < deadline:
        time.sleep(0.05)


@pytest.mark.parametrize("path", ["/api/v1/datasets", "/api/v1/presets?bits=8", "/metrics", "/readyz"])
def test_a_token_in_the_query_string_is_refused_on_rest(tmp_path, path):
    # Before: `?token=` opened every REST route as the header does, so the token went into
    # access logs, browser history and Referer headers.
    joined = "&" if "?" in path else "?"
    with gateway(tmp_path, token=TOKEN) as (client, _):
        for headers in ({}, HEADER):  # refused beside a good header too
            r = client.get(f"{path}{joined}token={TOKEN}", headers=headers)
            assert r.status_code == 401, (path, headers, r.text)
            assert r.json()["error"]["code"] == "unauthorized"
            assert "Authorization: Bearer header" in r.json()["error"]["message"]
            assert r.headers["www-authenticate"] == "Bearer"
        assert client.get(path, headers=HEADER).status_code in (200, 503)  # 503: /readyz, not yet


def test_rest_without_the_token_says_where_it_goes(tmp_path):
    with gateway(tmp_path, token=TOKEN) as (client, _):
        for headers in ({}, {"Authorization": "Bearer wrong"}, {"Authorization": f"Basic {TOKEN}"}):
            r = client.get("/api/v1/datasets", headers=headers)
            assert r.status_code == 401 and "Authorization: Bearer" in r.json()["error"]["message"]
        assert client.get("/api/v1/datasets", headers=HEADER).status_code == 200


def test_the_websocket_takes_the_token_in_the_query_or_the_header(tmp_path):
    hello = spb.ClientMessage(hello=spb.Hello(dataset="ct", width=8, height=8)).SerializeToString()

    def opened(ws) -> bool:
        ws.send_bytes(hello)
        m = spb.ServerMessage()
        m.ParseFromString(ws.receive_bytes())
        return m.WhichOneof("body") == "session_info"

    with gateway(tmp_path, token=TOKEN) as (client, _):
        with client.websocket_connect(f"/ws?token={TOKEN}") as ws:
            assert opened(ws)
        with client.websocket_connect("/ws", headers=HEADER) as ws:
            assert opened(ws)
        for url in ("/ws", "/ws?token=wrong"):
            with pytest.raises(WebSocketDisconnect) as refused:
                with client.websocket_connect(url) as ws:
                    opened(ws)
            assert refused.value.code == 1008 and "token" in refused.value.reason


def test_readyz_names_no_folder_without_the_token(tmp_path):
    # Before: the reason was the probe's own message, "no datasets in /the/data/folder".
    empty = tmp_path / "nothing here"
    empty.mkdir()
    with gateway(tmp_path, token=TOKEN, data_dir=empty) as (client, _):
        probed(client)
        r = client.get("/readyz")
        assert r.status_code == 503 and r.headers["retry-after"] == "1"
        assert str(tmp_path) not in r.text
        assert r.json() == {"ready": False, "reason": "the default dataset has not rendered through the cluster"}
        operator = client.get("/readyz", headers=HEADER).json()
        assert operator["ready"] is False and str(empty) in operator["detail"]["probe"]


def test_readyz_names_no_coordinator_without_the_token(tmp_path):
    # Before: "the render cluster at tcp://127.0.0.1:PORT is not reachable", to anyone.
    port = free_port()
    app = create_app(config(tmp_path, token=TOKEN, coordinator=f"tcp://127.0.0.1:{port}"))
    with TestClient(app) as client:  # the real connection to a coordinator that is not there
        probed(client)
        r = client.get("/readyz")
        assert r.status_code == 503
        assert str(port) not in r.text and "127.0.0.1" not in r.text and "tcp:" not in r.text
        assert r.json() == {"ready": False, "reason": "the render cluster is not connected"}
        operator = client.get("/readyz", headers=HEADER).json()
        assert operator["detail"]["cluster"] is False and str(port) in operator["detail"]["probe"]


def test_a_ready_gateway_says_only_that_it_is(tmp_path):
    # Before: {"ready": true, "cluster": true, "dataset": "ct"}: a dataset's id may name a patient.
    with gateway(tmp_path, token=TOKEN) as (client, _):
        probed(client)
        r = client.get("/readyz")
        assert r.status_code == 200 and r.json() == {"ready": True}
        assert client.get("/readyz", headers=HEADER).json() == {
            "ready": True, "detail": {"cluster": True, "dataset": "ct", "probe": "renders"}}


def test_without_a_token_readyz_has_no_detail_for_anyone(tmp_path):
    # No token configured: nobody has authenticated, so nobody gets the detail.
    empty = tmp_path / "empty"
    empty.mkdir()
    with gateway(tmp_path, data_dir=empty) as (client, _):
        probed(client)
        r = client.get("/readyz", headers=HEADER)
        assert r.json() == {"ready": False, "reason": "the default dataset has not rendered through the cluster"}

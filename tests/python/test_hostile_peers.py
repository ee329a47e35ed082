"""The cluster against peers that lie (issue 16), with CURVE off as the shipped compose file runs
it: raw ZeroMQ sockets register rogue workers on the coordinator's worker port and flood the
workers' tile ports with forged batches. The real workers survive, their memory stays flat, and
every frame still equals the local render."""
import os
import re
import time
from pathlib import Path

import pytest
import zmq

from gateway_harness import rpb
from test_cluster import Cluster, anonymous_resident, local, max_difference


@pytest.fixture
def cluster(tmp_path):
    c = Cluster(tmp_path, workers=2)
    yield c
    c.stop()


def frames_are_right(cluster, tmp_path, n=3):
    for i in range(n):
        view = ("--orbit", 20 + 40 * i, 15, 2.2, "--size", "96x72")
        got = cluster.render(tmp_path / f"got{i}.ppm", *view)
        assert got.returncode == 0, got.stderr
        assert max_difference(tmp_path / f"got{i}.ppm", local(tmp_path / f"want{i}.ppm", *view)) <= 1


def register(ctx, port, endpoint, budget=0):
    s = ctx.socket(zmq.DEALER)
    s.setsockopt(zmq.LINGER, 0)
    s.connect(f"tcp://127.0.0.1:{port + 1}")
    m = rpb.WorkerMessage()
    m.registration.threads = 1
    m.registration.tile_endpoint = endpoint
    m.registration.memory_budget_bytes = budget
    s.send(m.SerializeToString())
    return s


@pytest.mark.parametrize("endpoint", ["", "tcp://", "tcp://127.0.0.1", "ipc:///tmp/x",
                                      "tcp://127.0.0.1:99999", "tcp://a b:5", "tcp://h:5; rm"])
def test_a_rogue_registration_with_a_bad_endpoint_is_refused(cluster, tmp_path, endpoint):
    # Before: the endpoint went into every plan, and each real worker's connect to it threw and
    # ended the worker.
    ctx = zmq.Context.instance()
    rogue = register(ctx, cluster.port, endpoint)
    time.sleep(0.3)
    frames_are_right(cluster, tmp_path)
    assert "registration: tile endpoint" in Path(cluster.log.name).read_text()
    rogue.close()


def test_a_rogue_worker_with_a_tiny_budget_is_left_out(cluster, tmp_path):
    # Before: a 1-byte budget made placement fail every frame for everyone ("do not fit").
    ctx = zmq.Context.instance()
    rogue = register(ctx, cluster.port, "tcp://127.0.0.1:9", budget=1)
    time.sleep(0.3)
    for i in range(2):  # it never answers a plan: it is reaped, or never planned for
        view = ("--orbit", 30, 10 + 20 * i, 2.2, "--size", "96x72")
        got = cluster.render(tmp_path / f"g{i}.ppm", *view)
        assert got.returncode == 0, got.stderr
    assert "holds no brick" in Path(cluster.log.name).read_text()
    rogue.close()


def forged_batch(frame_id, pixels):
    m = rpb.PeerMessage()
    b = m.tile_batch
    b.frame_id, b.from_worker, b.last = frame_id, 0, False
    p = b.pieces.add()
    p.brick, p.rect.x1, p.rect.y1 = 0, pixels, 1
    p.rgba = bytes(8 * pixels)
    return m.SerializeToString()


@pytest.mark.skipif("asan" in os.environ.get("RENDASUNDER_BUILD", ""),
                    reason="AddressSanitizer keeps freed memory in quarantine")
def test_floods_of_early_batches_keep_memory_flat(cluster, tmp_path):
    # Before: batches for far-future frames (ids near 2^64) were kept for ever, 8 frames of them
    # with no bound on bytes: a few 64 MiB batches each pinned their memory in the worker.
    log = Path(cluster.log.name).read_text()
    tiles = re.findall(r"tiles at (tcp://127\.0\.0\.1:\d+)", log)
    pids = cluster.worker_pids()
    ctx = zmq.Context.instance()
    before = {pid: anonymous_resident(pid) for pid in pids}
    big = 8 << 20  # pixels: 64 MiB a batch
    for endpoint in tiles:
        s = ctx.socket(zmq.PUSH)
        s.setsockopt(zmq.LINGER, 2000)
        s.connect(endpoint)
        for frame_id in [2**64 - 1 - k for k in range(4)] + [2**63 + k for k in range(4)]:
            s.send(forged_batch(frame_id, big))
        s.close()
    time.sleep(3)
    frames_are_right(cluster, tmp_path)
    for pid in pids:
        assert anonymous_resident(pid) - before[pid] < 256 << 20, "a worker kept the flood"

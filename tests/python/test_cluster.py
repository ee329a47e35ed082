"""The render cluster as real processes on loopback: a coordinator and workers started by
rendasunder-cluster, frames requested by rendasunder-render --coordinator, compared with the
single-process render of the same inputs."""

import json
import math
import os
import random
import re
import signal
import socket
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import zmq

ROOT = Path(__file__).resolve().parents[2]
BIN = Path(os.environ.get("RENDASUNDER_BUILD", ROOT / "build")) / "bin"
ENV = {**os.environ, "ASAN_OPTIONS": "exitcode=86", "UBSAN_OPTIONS": "halt_on_error=1:exitcode=87"}


def ct_head():
    for d in (ROOT.parent / "shared" / "data", ROOT / "data"):
        if (d / "invesalius_cranium_ct" / "meta.json").exists():
            return d / "invesalius_cranium_ct"
    pytest.skip("no CT head dataset (run scripts/setup.sh)")


def free_port_pair():
    while True:
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        if port < 65000:
            with socket.socket() as s2:
                try:
                    s2.bind(("127.0.0.1", port + 1))
                    return port
                except OSError:
                    continue


class Cluster:
    def __init__(self, tmp_path, workers=3, replication=1, threshold=0.8, memory_budget=0,
                 renders=True, curve_key=None, extra=()):
        """`extra`: more rendasunder-cluster options."""
        self.data = tmp_path / "data"
        self.data.mkdir(exist_ok=True)
        link = self.data / "ct"
        if not link.exists():
            link.symlink_to(ct_head())
        self.port = free_port_pair()
        self.log = open(tmp_path / f"cluster_{self.port}.log", "w")
        self.proc = subprocess.Popen(
            [str(BIN / "rendasunder-cluster"), "--workers", str(workers), "--threads", "1",
             "--replication", str(replication), "--lb-threshold", str(threshold),
             "--memory-budget", str(memory_budget), "--data", str(self.data), "--port", str(self.port),
             *(["--curve-key", str(curve_key)] if curve_key else []), *extra],
            stdout=self.log, stderr=subprocess.STDOUT, env=ENV)
        self.url = f"tcp://127.0.0.1:{self.port}"
        deadline = time.time() + 30
        while time.time() < deadline:  # ready once every worker has registered
            if not renders or self.render(tmp_path / "ready.ppm", "--size", "16x12", check=False).returncode == 0:
                text = Path(self.log.name).read_text()
                if text.count("worker joined") >= workers:
                    return
            time.sleep(0.3)
        raise RuntimeError("cluster did not come up:\n" + Path(self.log.name).read_text())

    def render(self, out, *args, check=True):
        r = subprocess.run(
            [str(BIN / "rendasunder-render"), "--coordinator", self.url, "--dataset", "ct",
             "--data", str(self.data), "--tf", "bone", "--timeout", "30", "--out", str(out),
             *ONE_PROCESS, *map(str, args)], capture_output=True, text=True, env=ENV, timeout=120)
        if check:
            assert r.returncode == 0, r.stderr
        return r

    def worker_pids(self):
        pattern = f"rendasunder-worker --coordinator tcp://127.0.0.1:{self.port + 1} "
        out = subprocess.run(["pgrep", "-f", pattern], capture_output=True, text=True).stdout
        return [int(p) for p in out.split()]

    def stop(self):
        self.proc.send_signal(signal.SIGTERM)
        self.proc.wait(timeout=10)
        self.log.close()


# The object partition: bricks projected and their tiles composited, what the tests' clusters do
# (Cluster.render asks for it, and with one copy of each brick, replication 1 by default here,
# no worker holds the whole dataset for the image partition). The image partition terminates
# rays across bricks, within 1 - ert of the remaining light of this.
ONE_PROCESS = ("--partition", "object-blocked")
# The image partition, what a cluster whose workers all hold the dataset does for the CLI's and
# the gateway's requests.
IMAGE = ("--partition", "image-tiled")


def local(out, *args):
    r = subprocess.run([str(BIN / "rendasunder-render"), "--meta", str(ct_head() / "meta.json"),
                        "--tf", "bone", *ONE_PROCESS, "--out", str(out), *map(str, args)],
                       capture_output=True, text=True, env=ENV, timeout=120)
    assert r.returncode == 0, r.stderr
    return out


def ppm(path):
    data = Path(path).read_bytes()
    magic, size, maxval, pixels = data.split(b"\n", 3)
    return size, pixels


def max_difference(a, b):
    (sa, pa), (sb, pb) = ppm(a), ppm(b)
    assert sa == sb
    return max(abs(x - y) for x, y in zip(pa, pb))


def cameras(n, seed=1):
    rng = random.Random(seed)
    return [("--orbit", rng.uniform(0, 360), rng.uniform(-80, 80), rng.uniform(0.3, 3),
             "--fov", rng.uniform(25, 70)) for _ in range(n)]


@pytest.fixture
def cluster(tmp_path):
    c = Cluster(tmp_path)
    yield c
    c.stop()


def test_frames_match_the_single_process_render(cluster, tmp_path):
    for i, cam in enumerate(cameras(20)):
        args = (*cam, "--size", "160x120", "--ert", "1")
        got = cluster.render(tmp_path / f"c{i}.ppm", *args)
        assert got.returncode == 0
        want = local(tmp_path / f"l{i}.ppm", *args)
        assert max_difference(tmp_path / f"c{i}.ppm", want) <= 1, cam


def test_transfer_functions_are_told_apart(cluster, tmp_path):
    # Bodies are cached by (id, version) in the coordinator and its workers: two clients with
    # different transfer functions must each get their own picture.
    for tf in ("bone", "hot", "bone"):
        got = cluster.render(tmp_path / f"{tf}.ppm", "--tf", tf, "--size", "96x72") and tmp_path / f"{tf}.ppm"
        want = local(tmp_path / f"{tf}_local.ppm", "--tf", tf, "--size", "96x72")
        assert max_difference(got, want) <= 1, tf


def auto_bricks(meta, tmp_path):
    """The bricks `auto` makes of a dataset on this machine (the edge follows its L2): their
    count and the bytes of the largest, with its ghost borders."""
    r = subprocess.run([str(BIN / "rendasunder-render"), "--meta", str(meta), "--size", "8x8",
                        "--out", str(tmp_path / "edge.ppm")], capture_output=True, text=True, env=ENV)
    edge = int(re.search(r"auto chose edge (\d+)", r.stderr).group(1))
    cells = [d - 1 for d in json.loads(meta.read_text())["dims"]]
    return math.prod(-(-c // edge) for c in cells), math.prod(min(edge, c) + 3 for c in cells)


def test_memory_budgets_bound_the_caches(tmp_path):
    # The CT head in auto bricks (18 of at most 99^3 bytes where the L2 is 2 MiB). Three quarters
    # of a budget hold bricks: one for 1.5 copies of each brick over 3 workers turns R=3 into
    # 1.5, and the pictures stay right.
    count, brick = auto_bricks(ct_head() / "meta.json", tmp_path)
    slots = -(-count // 2)  # 3 workers x slots = 1.5 x count (count even)
    c = Cluster(tmp_path, replication=3, memory_budget=(slots * 4 // 3 + 1) * brick)
    try:
        for i, cam in enumerate(cameras(3, seed=5)):
            got = tmp_path / f"b{i}.ppm"
            c.render(got, *cam, "--size", "96x72")
            assert max_difference(got, local(tmp_path / f"l{i}.ppm", *cam, "--size", "96x72")) <= 1
        log = Path(c.log.name).read_text()
        assert f"memory budgets hold {slots} bricks a worker: replication {3 * slots / count:.6f}" in log
    finally:
        c.stop()
    # 2 slots a worker cannot hold one copy of the bricks: a clear error, not a wrong picture.
    # (rendasunder-cluster refuses such budgets at start; workers started on their own are told
    # by the coordinator.)
    split = tmp_path / "split"
    split.mkdir()
    c = SplitCluster(split, workers=3, memory_budget=3 * brick)
    try:
        deadline = time.time() + 20
        while c.logs().count("worker joined") < 3 and time.time() < deadline:
            time.sleep(0.2)
        r = subprocess.run([str(BIN / "rendasunder-render"), "--coordinator", c.url, "--dataset", "ct",
                            "--data", str(c.data), "--timeout", "10", "--size", "64x48", "--out",
                            str(split / "none.ppm")], capture_output=True, text=True, env=ENV)
        assert r.returncode != 0 and "do not fit in 3 workers' memory budgets (2 slots each)" in r.stderr
    finally:
        c.stop()


def anonymous_resident(pid):
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("RssAnon:"):
            return int(line.split()[1]) * 1024
    return 0


@pytest.mark.skipif("asan" in os.environ.get("RENDASUNDER_BUILD", ""),
                    reason="AddressSanitizer keeps freed memory in quarantine")
def test_workers_keep_their_budget_while_bricks_move(tmp_path):
    # A 384^3 volume is 343 bricks of 59^3 bytes in edge 56 (set: `auto` follows the L2, and
    # picks 56 for an L2 of 512 KiB); three workers of 32 MiB have 122 slots each (366 for 343
    # bricks: full caches, so moves are swaps) and 20 bricks of transit a frame. Close views at
    # threshold 0.95 move bricks every frame, and each of a worker's ~115 bricks covers much of
    # the screen: its tiles would take 27-42 frames' worth (8-13 MiB at 160x120), past the 4 MiB
    # its budget leaves them, so such frames go in strips. No worker's memory may grow by more
    # than its budget, sampled all along, not only at the end; the pictures stay right.
    n, budget = 384, 32 << 20
    data = tmp_path / "data"
    (data / "vol").mkdir(parents=True)
    rng = np.random.default_rng(4)
    volume = rng.integers(0, 256, (n, n, n), dtype="uint8")  # every brick costs, none is empty
    (data / "vol" / "vol.raw").write_bytes(volume.tobytes())
    (data / "vol" / "meta.json").write_text(json.dumps(
        {"name": "vol", "raw_file": "vol.raw", "dims": [n, n, n], "dtype": "uint8",
         "spacing_mm": [1, 1, 1]}))
    c = Cluster(tmp_path, workers=3, threshold=0.95, memory_budget=budget, renders=False,
                extra=("--brick-edge", "56"))
    try:
        pids = c.worker_pids()
        assert len(pids) == 3
        baseline = {pid: anonymous_resident(pid) for pid in pids}
        peak = dict(baseline)
        done = threading.Event()

        def sample():
            while not done.wait(0.02):
                for pid in pids:
                    peak[pid] = max(peak[pid], anonymous_resident(pid))

        sampler = threading.Thread(target=sample)
        sampler.start()
        moved = 0
        try:
            for i, cam in enumerate(cameras(16, seed=9)):
                r = subprocess.run(
                    [str(BIN / "rendasunder-render"), "--coordinator", c.url, "--dataset", "vol",
                     "--data", str(data), "--tf", "grayscale", "--timeout", "60", "--stats",
                     "--size", "160x120", "--out", str(tmp_path / f"m{i}.ppm"), *map(str, cam)],
                    capture_output=True, text=True, env=ENV, timeout=120)
                assert r.returncode == 0, r.stderr
                moved += json.loads(r.stdout.splitlines()[-1])["bricks_moved"]
        finally:
            done.set()
            sampler.join()
        assert moved > 0, "no bricks moved: the test shows nothing"
        for i, cam in list(enumerate(cameras(16, seed=9)))[::6]:
            want = tmp_path / f"l{i}.ppm"
            r = subprocess.run([str(BIN / "rendasunder-render"), "--meta", str(data / "vol" / "meta.json"),
                                "--bricks", "56", "--tf", "grayscale", *ONE_PROCESS, "--size", "160x120",
                                "--out", str(want), *map(str, cam)], capture_output=True, text=True,
                               env=ENV, timeout=120)
            assert r.returncode == 0, r.stderr
            assert max_difference(tmp_path / f"m{i}.ppm", want) <= 1, i
        # Besides its bricks a worker holds a frame's working set, which the baseline (before the
        # first frame) leaves out: 160x120 rays and tiles, tables, under 1 MiB (seen: 0.5 MiB).
        working_set = 1 << 20
        for pid in pids:
            grown = peak[pid] - baseline[pid]
            assert grown <= budget + working_set, \
                f"worker {pid} grew by {grown / 2**20:.1f} MiB, budget {budget >> 20} MiB + 1 MiB of frame"
    finally:
        c.stop()


def test_a_brick_store_renders_alike_with_and_without_multiresolution(tmp_path):
    # The CT head ingested into a brick store: workers read their bricks, and the coarse levels
    # the ingester wrote, from its chunks; the single process reads level 0 and makes its coarse
    # levels itself. Equal pictures say the two agree on every level.
    data = tmp_path / "data"
    data.mkdir()
    meta = json.loads((ct_head() / "meta.json").read_text())
    subprocess.run([str(BIN / "rendasunder-ingest"), str(ct_head() / meta["raw_file"]), "--out",
                    str(data / "ct"), "--dims", *map(str, meta["dims"]), "--dtype", "uint8",
                    "--spacing", *map(str, meta["spacing_mm"]), "--quiet"], check=True, env=ENV)
    c = Cluster(tmp_path)
    try:
        coarse = 0
        for i, cam in enumerate(cameras(6, seed=3)):
            pictures = []
            for extra in ((), ("--multires",)):
                args = (*cam, "--size", "120x90", "--ert", "1", *extra)
                got = tmp_path / f"c{i}{len(extra)}.ppm"
                c.render(got, *args)
                want = tmp_path / f"l{i}{len(extra)}.ppm"
                r = subprocess.run([str(BIN / "rendasunder-render"), "--meta", str(data / "ct" / "meta.json"),
                                    "--tf", "bone", *ONE_PROCESS, "--out", str(want), *map(str, args)],
                                   capture_output=True, text=True, env=ENV, timeout=120)
                assert r.returncode == 0, r.stderr
                assert max_difference(got, want) <= 1, (cam, extra)
                pictures.append(got)
            coarse += max_difference(*pictures) > 0
        assert coarse > 0, "no camera sampled a coarser level"
    finally:
        c.stop()


def test_a_budget_too_small_for_a_share_is_refused_at_start(tmp_path):
    data = tmp_path / "data"
    data.mkdir()
    (data / "ct").symlink_to(ct_head())
    r = subprocess.run([str(BIN / "rendasunder-cluster"), "--workers", "2", "--memory-budget",
                        str(4 << 20), "--data", str(data), "--port", str(free_port_pair())],
                       capture_output=True, text=True, env=ENV, timeout=30)
    assert r.returncode == 2
    assert re.search(r"dataset 'ct' has \d+ bricks .* each of 2 workers must hold \d+ of them .* "
                     r"more than --memory-budget 4 MiB", r.stderr), r.stderr


def test_the_brick_edge_can_be_set_and_is_checked(tmp_path):
    # --brick-edge replaces the L2's choice for the whole cluster (workers are told it in each
    # plan); the budget check at start counts the bricks it makes: the CT head's 255x255x107
    # cells in bricks of 8 are 32 x 32 x 14.
    data = tmp_path / "data"
    data.mkdir()
    (data / "ct").symlink_to(ct_head())
    run = lambda program, *args: subprocess.run(
        [str(BIN / program), *args, "--data", str(data), "--port", str(free_port_pair())],
        capture_output=True, text=True, env=ENV, timeout=30)
    r = run("rendasunder-cluster", "--workers", "2", "--brick-edge", "8", "--memory-budget", str(4 << 20))
    assert r.returncode == 2 and "dataset 'ct' has 14336 bricks of up to 1 KiB" in r.stderr, r.stderr
    for bad in ("4", "2000", "x"):
        r = run("rendasunder-cluster", "--workers", "2", "--brick-edge", bad)
        assert r.returncode == 2 and "--brick-edge must be 8..1024" in r.stderr, (bad, r.stderr)
        r = run("rendasunder-coordinator", "--brick-edge", bad)
        assert r.returncode == 2 and "--brick-edge must be 8..1024" in r.stderr, (bad, r.stderr)


def test_stats_carry_the_cluster_figures(cluster, tmp_path):
    r = cluster.render(tmp_path / "s.jpg", "--orbit", 30, 20, 2, "--size", "200x150", "--stats")
    line = json.loads(r.stdout.splitlines()[0])
    for key in ("ms", "samples", "plan_ms", "encode_ms", "tile_bytes", "estimated_balance",
                "measured_balance", "workers"):
        assert key in line
    assert len(line["workers"]) == 3
    assert (tmp_path / "s.jpg").read_bytes()[:2] == b"\xff\xd8"


def test_repeat_asks_the_cluster_for_the_frame_again(cluster, tmp_path):
    """--repeat through a cluster: the frame asked for again, back to back, each with its own
    figures, and the last one written: the picture of a single request (to the cluster's bar of
    1/255: the object partition's bricks may move between the requests)."""
    from test_gateway import assert_same_picture
    args = ("--orbit", 30, 20, 2, "--size", "96x72")
    once = cluster.render(tmp_path / "once.png", *args)
    r = cluster.render(tmp_path / "again.png", *args, "--repeat", 3, "--stats")
    lines = [json.loads(x) for x in r.stdout.splitlines()]
    assert [x["frame"] for x in lines] == [1, 1, 1]
    assert all(len(x["workers"]) == 3 for x in lines)
    assert_same_picture((tmp_path / "again.png").read_bytes(), (tmp_path / "once.png").read_bytes())
    assert once.returncode == 0


def test_a_large_png_is_encoded_off_the_coordinators_loop(tmp_path):
    # Before: a 4096x4096 PNG (some 4 s of zlib here) was compressed inside the coordinator's
    # message loop; its workers heard nothing for longer than their liveness, reconnected and
    # dropped their caches. Now it is encoded on a thread of its own.
    c = Cluster(tmp_path, workers=2)
    try:
        r = c.render(tmp_path / "big.png", "--size", "4096x4096", "--step", "2", "--stats")
        assert json.loads(r.stdout.splitlines()[-1])["encode_ms"] > 0
        assert (tmp_path / "big.png").read_bytes()[16:24] == struct.pack(">II", 4096, 4096)
        time.sleep(0.5)
        log = Path(c.log.name).read_text()
        assert log.count("worker joined") == 2, log
        assert "silent" not in log
    finally:
        c.stop()


def test_a_dataset_on_every_worker_is_partitioned_by_image(tmp_path):
    # Replication 2 on 2 workers (make run's cluster): each traces a band of rows across every
    # brick, early termination and all, so the frame is the single process's image partition and
    # no tile goes between workers. With one copy of each brick the object partition serves it.
    for replication, partition, tiles in ((2, "image-tiled", 0), (1, "object-blocked", None)):
        c = Cluster(tmp_path, workers=2, replication=replication)
        try:
            for i, cam in enumerate(cameras(4, seed=7)):
                args = (*cam, "--size", "128x96")
                got = tmp_path / f"i{replication}_{i}.ppm"
                stats = json.loads(c.render(got, *args, "--partition", "image-tiled", "--stats").stdout)
                assert stats["cluster_partition"] == partition
                if tiles is not None:
                    assert stats["tile_bytes"] == tiles
                want = local(tmp_path / f"il{replication}_{i}.ppm", *args, "--partition", partition)
                assert max_difference(got, want) <= 1, (replication, cam)
        finally:
            c.stop()


def test_workers_whose_threads_fit_the_cores_each_have_their_own(tmp_path):
    # A band of the image partition is cut by its worker's last measured speed: a worker moved
    # between cores of unequal speed defeats that. Workers that fit get cores of their own;
    # more than fit are left to the scheduler.
    def allowed(pid):
        status = Path(f"/proc/{pid}/status").read_text()
        return re.search(r"Cpus_allowed_list:\s*(\S+)", status).group(1)
    cores = len(os.sched_getaffinity(0))
    for workers in (2, cores + 1):
        c = Cluster(tmp_path, workers=workers, renders=False)
        try:
            lists = [allowed(p) for p in c.worker_pids()]
            assert len(lists) == workers
            if workers <= cores:
                assert len(set(lists)) == workers and all(x.isdigit() for x in lists), lists
                assert "each worker on 1 core of its own" in Path(c.log.name).read_text()
            else:
                assert len(set(lists)) == 1 and not lists[0].isdigit(), lists
        finally:
            c.stop()


def test_replication_and_threshold_leave_the_picture_alone(tmp_path):
    images = {}
    moved = 0
    for name, r, threshold in (("r1", 1, 0.8), ("r3", 3, 0.8), ("moving", 1, 0.95)):
        c = Cluster(tmp_path, replication=r, threshold=threshold)
        try:
            for i, cam in enumerate(cameras(6, seed=2)):
                out = tmp_path / f"{name}_{i}.ppm"
                res = c.render(out, *cam, "--size", "128x96", "--stats")
                moved += json.loads(res.stdout)["bricks_moved"] if name == "moving" else 0
                images.setdefault(i, []).append(out)
        finally:
            c.stop()
    for outs in images.values():
        assert max_difference(outs[0], outs[1]) <= 1
        assert max_difference(outs[0], outs[2]) <= 1
    assert moved > 0


def test_a_killed_worker_is_survived(cluster, tmp_path):
    pids = cluster.worker_pids()
    assert len(pids) == 3, pids
    frames = cameras(12, seed=3)
    start = time.time()
    recovered_at = None
    for i, cam in enumerate(frames):
        if i == 3:
            os.kill(pids[0], signal.SIGKILL)
            killed = time.time()
        args = (*cam, "--size", "128x96")
        cluster.render(tmp_path / f"k{i}.ppm", *args)
        if i == 3:
            recovered_at = time.time() - killed
        assert max_difference(tmp_path / f"k{i}.ppm", local(tmp_path / f"kl{i}.ppm", *args)) <= 1
    print(f"frame after the kill arrived {recovered_at:.2f} s later; run took {time.time() - start:.1f} s")
    assert "is silent: removed" in Path(cluster.log.name).read_text()


def test_garbage_on_every_socket_is_dropped(cluster, tmp_path):
    ctx = zmq.Context.instance()
    tile_ports = [int(p) for p in re.findall(r"tiles at tcp://127\.0\.0\.1:(\d+)",
                                             Path(cluster.log.name).read_text())]
    assert len(tile_ports) >= 3
    for port in (cluster.port, cluster.port + 1, *tile_ports):
        kind = zmq.PUSH if port in tile_ports else zmq.DEALER
        s = ctx.socket(kind)
        s.setsockopt(zmq.LINGER, 200)
        s.connect(f"tcp://127.0.0.1:{port}")
        s.send(b"\x00\xff garbage \x12\x34")
        s.send(b"\x0a\x05ab")                    # a truncated protobuf
        s.send_multipart([b"two", b"frames"])
        s.close()
        with socket.create_connection(("127.0.0.1", port)) as raw:  # not even ZeroMQ
            raw.sendall(os.urandom(4096))
    time.sleep(0.3)
    cluster.render(tmp_path / "after.ppm", "--orbit", 10, 10, 2, "--size", "64x48")


def test_a_refused_request_is_answered_under_its_own_id(cluster):
    # Before: a request the coordinator refused (here a NaN opacity) was answered under id 0, so
    # the client waiting for its own id heard nothing until its timeout.
    sys.path.insert(0, str(ROOT / "build" / "python"))
    from rendasunder.v1 import render_pb2 as rpb
    r = rpb.FrameRequest(request_id=77, dataset="ct")
    r.camera.eye.z, r.camera.up.y, r.camera.fov_deg = 500, 1, 30
    r.transfer_function.id, r.transfer_function.version = "t", 1
    r.transfer_function.body.opacity.add(value=0, alpha=float("nan"))
    r.transfer_function.body.color.add(value=0, r=1, g=1, b=1)
    s = zmq.Context.instance().socket(zmq.DEALER)
    s.linger = 0
    s.connect(cluster.url)
    s.send(r.SerializeToString())
    assert s.poll(5000), "no answer"
    reply = rpb.FrameResult.FromString(s.recv())
    s.close()
    assert reply.request_id == 77
    assert reply.error.code == rpb.ERROR_CODE_INVALID_REQUEST and "opacity" in reply.error.message


def test_bad_requests_get_errors(cluster, tmp_path):
    r = subprocess.run([str(BIN / "rendasunder-render"), "--coordinator", cluster.url, "--dataset",
                        "nope", "--data", str(cluster.data), "--out", str(tmp_path / "x.png")],
                       capture_output=True, text=True, env=ENV)
    assert r.returncode == 1 and "nope" in r.stderr
    ctx = zmq.Context.instance()
    s = ctx.socket(zmq.DEALER)
    s.setsockopt(zmq.LINGER, 0)
    s.connect(cluster.url)
    s.send(b"not a frame request")
    assert s.poll(5000), "no error reply to a malformed request"
    reply = s.recv()  # a FrameResult whose Error names the problem
    assert b"frame request" in reply, reply
    s.close()


def test_no_cluster_is_a_clear_error(tmp_path):
    data = tmp_path / "data"
    data.mkdir()
    (data / "ct").symlink_to(ct_head())
    r = subprocess.run([str(BIN / "rendasunder-render"), "--coordinator",
                        f"tcp://127.0.0.1:{free_port_pair()}", "--dataset", "ct", "--data", str(data),
                        "--timeout", "1", "--out", str(tmp_path / "x.png")],
                       capture_output=True, text=True, env=ENV)
    assert r.returncode == 1 and "no answer" in r.stderr


class SplitCluster:
    """A coordinator and workers started one by one, not by rendasunder-cluster (which stops
    them all when its coordinator exits), so that a test can kill and restart the coordinator."""

    def __init__(self, tmp_path, workers=2, memory_budget=0):
        self.data = tmp_path / "data"
        self.data.mkdir()
        (self.data / "ct").symlink_to(ct_head())
        self.port = free_port_pair()
        self.url = f"tcp://127.0.0.1:{self.port}"
        self.log = open(tmp_path / "restart.log", "w")
        self.start_coordinator()
        self.workers = [subprocess.Popen(
            [str(BIN / "rendasunder-worker"), "--coordinator", f"tcp://127.0.0.1:{self.port + 1}",
             "--data", str(self.data), "--threads", "1", "--memory-budget", str(memory_budget)],
            stdout=self.log, stderr=subprocess.STDOUT, env=ENV) for _ in range(workers)]

    def start_coordinator(self):
        self.coordinator = subprocess.Popen(
            [str(BIN / "rendasunder-coordinator"), "--data", str(self.data), "--port", str(self.port)],
            stdout=self.log, stderr=subprocess.STDOUT, env=ENV)

    def kill_coordinator(self):
        self.coordinator.kill()
        self.coordinator.wait()

    def logs(self):
        return Path(self.log.name).read_text()

    def stop(self):
        for p in [self.coordinator, *self.workers]:
            p.send_signal(signal.SIGTERM)
        for p in [self.coordinator, *self.workers]:
            p.wait(timeout=10)
        self.log.close()


def test_workers_survive_a_coordinator_restart(tmp_path):
    c = SplitCluster(tmp_path)

    def until_ok(name):
        deadline = time.time() + 20
        while time.time() < deadline:
            r = subprocess.run([str(BIN / "rendasunder-render"), "--coordinator", c.url, "--dataset",
                                "ct", "--data", str(c.data), "--size", "64x48", "--timeout", "5",
                                "--out", str(tmp_path / name)], capture_output=True, text=True, env=ENV)
            if r.returncode == 0:
                return True
            time.sleep(0.3)
        return False

    def until_logged(text, count=1):
        deadline = time.time() + 20
        while c.logs().count(text) < count and time.time() < deadline:
            time.sleep(0.1)
        return c.logs().count(text) >= count

    try:
        assert until_ok("before.png")
        # Every worker registered before the kill: a Registration still on its way would reach
        # the new coordinator without the worker's reconnecting, and show nothing.
        assert until_logged("worker joined", len(c.workers)), c.logs()
        c.kill_coordinator()
        c.start_coordinator()
        assert until_ok("after.png"), c.logs()
        # The workers notice the silence within their liveness (1 s), whether or not a frame has
        # already come through one of them.
        assert until_logged("reconnecting", len(c.workers)), c.logs()
    finally:
        c.stop()


def test_curve_keeps_out_whoever_lacks_the_cluster_key(tmp_path):
    key, other = tmp_path / "cluster.key", tmp_path / "other.key"
    for k in (key, other):
        subprocess.run([str(BIN / "rendasunder-keygen"), str(k)], check=True, capture_output=True, env=ENV)
    assert oct(key.stat().st_mode & 0o777) == "0o600"
    # A key file others can read is refused, by the processes and the gateway alike. Before: used.
    shared = tmp_path / "shared.key"
    shared.write_text(key.read_text())
    shared.chmod(0o644)
    r = subprocess.run([str(BIN / "rendasunder-coordinator"), "--curve-key", str(shared), "--port",
                        str(free_port_pair())], capture_output=True, text=True, env=ENV, timeout=30)
    assert r.returncode == 2 and "can be read by others" in r.stdout + r.stderr, r.stdout + r.stderr
    sys.path.insert(0, str(ROOT / "server"))
    from gateway.cluster import load_curve_key
    with pytest.raises(ValueError, match="can be read by others"):
        load_curve_key(str(shared))
    # Written over an existing file that others could read, the key is private again.
    subprocess.run([str(BIN / "rendasunder-keygen"), str(shared)], check=True, capture_output=True, env=ENV)
    assert oct(shared.stat().st_mode & 0o777) == "0o600"
    c = Cluster(tmp_path, workers=2, renders=False, curve_key=key)
    try:
        # With the key: frames, equal to the local render.
        deadline = time.time() + 20
        while c.render(tmp_path / "k.ppm", "--size", "48x36", "--curve-key", key, "--timeout", "3",
                       check=False).returncode != 0:
            assert time.time() < deadline, Path(c.log.name).read_text()
        assert max_difference(tmp_path / "k.ppm", local(tmp_path / "l.ppm", "--size", "48x36")) <= 1
        # Without it, or with another key: no frame, and a message that says why.
        for extra in ((), ("--curve-key", other)):
            r = c.render(tmp_path / "x.ppm", "--size", "48x36", "--timeout", "2", *extra, check=False)
            assert r.returncode != 0 and ("CURVE" in r.stderr or "curve-key" in r.stderr), r.stderr
        # A client that knows the cluster's public key but holds another secret: the ZAP check.
        public = key.read_text().split("public=")[1].split()[0].encode()
        ctx = zmq.Context.instance()
        s = ctx.socket(zmq.DEALER)
        s.linger = 0
        s.curve_publickey, s.curve_secretkey = zmq.curve_keypair()
        s.curve_serverkey = public
        s.connect(c.url)
        s.send(b"\x08\x01")
        assert s.poll(2000) == 0
        s.close()
        assert "refused a connection" in Path(c.log.name).read_text()
        # A worker without the key never joins.
        plain = subprocess.Popen([str(BIN / "rendasunder-worker"), "--coordinator",
                                  f"tcp://127.0.0.1:{c.port + 1}", "--data", str(c.data)],
                                 stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=ENV)
        time.sleep(2)
        plain.terminate()
        plain.wait(timeout=10)
        assert Path(c.log.name).read_text().count("worker joined") == 2
    finally:
        c.stop()

"""The cluster across hosts: a worker in a network namespace of its own, reached over a veth pair,
joins a coordinator and a worker on the host side and renders with them. Skipped with the reason
where namespaces cannot be made (not root, no iproute2)."""

import math
import os
import shutil
import signal
import subprocess
import time
from pathlib import Path

import pytest

from test_cluster import BIN, ENV, IMAGE, ct_head, free_port_pair, local, max_difference

HOST_IP, NS_IP = "10.77.0.1", "10.77.0.2"


def sh(*args):
    return subprocess.run(args, capture_output=True, text=True)


def run_or_skip(what, *cmds):
    """Network set-up commands in order; the first that fails skips the test, saying why."""
    for cmd in cmds:
        r = sh(*cmd)
        if r.returncode != 0:
            pytest.skip(f"cannot set up {what}: {' '.join(cmd)}: {r.stderr.strip()}")


def stop(procs):
    """SIGTERM to each of `procs` still running, then each is waited for (killed after 10 s)."""
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
    for p in procs:
        try:
            p.wait(timeout=10)
        except subprocess.TimeoutExpired:
            p.kill()


@pytest.fixture
def namespace():
    if os.geteuid() != 0 or not shutil.which("ip"):
        pytest.skip("network namespaces need root and iproute2")
    tag = str(os.getpid() % 100000)
    ns, host_end, ns_end = f"ra-ns{tag}", f"ra-h{tag}", f"ra-n{tag}"
    if sh("ip", "netns", "add", ns).returncode != 0:
        pytest.skip("cannot create a network namespace here")
    try:
        run_or_skip("the veth pair",
                    ("ip", "link", "add", host_end, "type", "veth", "peer", "name", ns_end),
                    ("ip", "link", "set", ns_end, "netns", ns),
                    ("ip", "addr", "add", f"{HOST_IP}/24", "dev", host_end),
                    ("ip", "link", "set", host_end, "up"),
                    ("ip", "netns", "exec", ns, "ip", "addr", "add", f"{NS_IP}/24", "dev", ns_end),
                    ("ip", "netns", "exec", ns, "ip", "link", "set", ns_end, "up"),
                    ("ip", "netns", "exec", ns, "ip", "link", "set", "lo", "up"))
        yield ns
    finally:
        sh("ip", "link", "del", host_end)
        sh("ip", "netns", "del", ns)


def test_a_worker_on_another_host_renders(namespace, tmp_path):
    data = tmp_path / "data"
    data.mkdir()
    (data / "ct").symlink_to(ct_head())
    port = free_port_pair()
    log = open(tmp_path / "hosts.log", "w")
    procs = [subprocess.Popen([str(BIN / "rendasunder-coordinator"), "--data", str(data),
                               "--port", str(port), "--bind", HOST_IP],
                              stdout=log, stderr=subprocess.STDOUT, env=ENV)]
    worker = [str(BIN / "rendasunder-worker"), "--coordinator", f"tcp://{HOST_IP}:{port + 1}",
              "--data", str(data), "--threads", "1"]
    procs.append(subprocess.Popen([*worker, "--host", HOST_IP], stdout=log,
                                  stderr=subprocess.STDOUT, env=ENV))
    procs.append(subprocess.Popen(["ip", "netns", "exec", namespace, *worker, "--host", NS_IP],
                                  stdout=log, stderr=subprocess.STDOUT, env=ENV))
    try:
        deadline = time.time() + 20
        while Path(log.name).read_text().count("worker joined") < 2 and time.time() < deadline:
            time.sleep(0.2)
        text = Path(log.name).read_text()
        assert f"tiles at tcp://{NS_IP}:" in text, text
        args = ("--orbit", 40, 25, 1.8, "--size", "160x120", "--tf", "bone")
        out = tmp_path / "hosts.ppm"
        r = subprocess.run([str(BIN / "rendasunder-render"), "--coordinator",
                            f"tcp://{HOST_IP}:{port}", "--dataset", "ct", "--data", str(data),
                            "--timeout", "30", "--stats", "--out", str(out), *map(str, args)],
                           capture_output=True, text=True, env=ENV, timeout=60)
        assert r.returncode == 0, r.stderr + Path(log.name).read_text()
        assert '"workers":[' in r.stdout and r.stdout.count('"worker":') == 2
        # Both workers hold the dataset (the coordinator's replication 2): the image partition.
        assert '"cluster_partition":"image-tiled"' in r.stdout, r.stdout
        assert max_difference(out, local(tmp_path / "local.ppm", *args, *IMAGE)) <= 1
    finally:
        stop(procs)
        log.close()


BRIDGE_IP = "10.78.0.1"
HOSTS = {"coordinator": "10.78.0.10", "gateway": "10.78.0.11", "worker_a": "10.78.0.12",
         "worker_b": "10.78.0.13"}


@pytest.fixture
def hosts():
    """Four hosts: a namespace each, joined by a bridge (the test process reaches them through
    it at BRIDGE_IP)."""
    if os.geteuid() != 0 or not shutil.which("ip"):
        pytest.skip("network namespaces need root and iproute2")
    tag = str(os.getpid() % 10000)
    bridge = f"ra-br{tag}"
    made = []
    try:
        if sh("ip", "link", "add", bridge, "type", "bridge").returncode != 0:
            pytest.skip("cannot create a bridge here")
        run_or_skip("the bridge", ("ip", "addr", "add", f"{BRIDGE_IP}/24", "dev", bridge),
                    ("ip", "link", "set", bridge, "up"))
        names = {}
        for i, (role, ip) in enumerate(HOSTS.items()):
            ns, outer, inner = f"ra-host{tag}-{i}", f"ra-b{tag}{i}", f"ra-i{tag}{i}"
            if sh("ip", "netns", "add", ns).returncode != 0:
                pytest.skip("cannot create a network namespace here")
            made.append((ns, outer))
            run_or_skip(f"host {role}",
                        ("ip", "link", "add", outer, "type", "veth", "peer", "name", inner),
                        ("ip", "link", "set", inner, "netns", ns),
                        ("ip", "link", "set", outer, "master", bridge),
                        ("ip", "link", "set", outer, "up"),
                        ("ip", "netns", "exec", ns, "ip", "addr", "add", f"{ip}/24", "dev", inner),
                        ("ip", "netns", "exec", ns, "ip", "link", "set", inner, "up"),
                        ("ip", "netns", "exec", ns, "ip", "link", "set", "lo", "up"))
            names[role] = ns
        yield names
    finally:
        for ns, outer in made:
            sh("ip", "link", "del", outer)
            sh("ip", "netns", "del", ns)
        sh("ip", "link", "del", bridge)


def test_gateway_coordinator_and_workers_on_four_hosts(hosts, tmp_path):
    import httpx

    from gateway_harness import Gateway
    from test_gateway import assert_same_picture

    data = tmp_path / "data"
    data.mkdir()
    (data / "ct").symlink_to(ct_head())
    log = open(tmp_path / "hosts.log", "w")
    on = lambda role: ["ip", "netns", "exec", hosts[role]]  # noqa: E731
    coordinator = HOSTS["coordinator"]
    procs = [subprocess.Popen([*on("coordinator"), str(BIN / "rendasunder-coordinator"), "--data", str(data),
                               "--bind", coordinator, "--port", "7000"],
                              stdout=log, stderr=subprocess.STDOUT, env=ENV)]
    workers = {}
    for role in ("worker_a", "worker_b"):
        workers[role] = subprocess.Popen(
            [*on(role), str(BIN / "rendasunder-worker"), "--coordinator", f"tcp://{coordinator}:7001",
             "--data", str(data), "--host", HOSTS[role], "--threads", "1"],
            stdout=log, stderr=subprocess.STDOUT, env=ENV)
    gw = None
    try:
        gw = Gateway(tmp_path, f"tcp://{coordinator}:7000", data, host=HOSTS["gateway"],
                     prefix=on("gateway"))
        deadline = time.time() + 30
        while Path(log.name).read_text().count("worker joined") < 2:
            assert time.time() < deadline, Path(log.name).read_text()
            time.sleep(0.2)

        centre = (122.02, 122.02, 80.25)

        def snapshot(az):
            a = math.radians(az)
            eye = [centre[0] + 400 * math.sin(a), centre[1] + 400 * math.cos(a), centre[2] + 100]
            r = httpx.post(f"{gw.url}/api/v1/datasets/ct/snapshot", timeout=60, json={
                "camera": {"eye": eye, "center": list(centre), "up": [0, 0, 1]}, "tf": "bone",
                "width": 96, "height": 72, "format": "png"})
            assert r.status_code == 200, r.text
            want = local(tmp_path / f"want{az}.png", "--eye", *eye, "--center", *centre,
                         "--up", 0, 0, 1, "--size", "96x72", *IMAGE)  # as the gateway asks
            assert_same_picture(r.content, want.read_bytes())

        for az in (0, 60, 120):
            snapshot(az)
        workers["worker_a"].kill()  # one host's worker dies
        workers["worker_a"].wait()
        for az in (180, 240, 300):
            snapshot(az)  # late maybe, but every one arrives, right
        assert "worker at tcp://" + HOSTS["worker_a"] in Path(log.name).read_text()
    finally:
        if gw:
            gw.stop()
        stop([*procs, *workers.values()])
        log.close()

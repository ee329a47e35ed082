"""The cluster across hosts: a worker in a network namespace of its own, reached over a veth pair,
joins a coordinator and a worker on the host side and renders with them. Skipped with the reason
where namespaces cannot be made (not root, no iproute2)."""

import os
import shutil
import signal
import subprocess
import time
from pathlib import Path

import pytest

from test_cluster import BIN, ENV, ct_head, free_port_pair, local, max_difference

HOST_IP, NS_IP = "10.77.0.1", "10.77.0.2"


def sh(*args):
    return subprocess.run(args, capture_output=True, text=True)


@pytest.fixture
def namespace():
    if os.geteuid() != 0 or not shutil.which("ip"):
        pytest.skip("network namespaces need root and iproute2")
    tag = str(os.getpid() % 100000)
    ns, host_end, ns_end = f"ra-ns{tag}", f"ra-h{tag}", f"ra-n{tag}"
    if sh("ip", "netns", "add", ns).returncode != 0:
        pytest.skip("cannot create a network namespace here")
    try:
        for cmd in (("ip", "link", "add", host_end, "type", "veth", "peer", "name", ns_end),
                    ("ip", "link", "set", ns_end, "netns", ns),
                    ("ip", "addr", "add", f"{HOST_IP}/24", "dev", host_end),
                    ("ip", "link", "set", host_end, "up"),
                    ("ip", "netns", "exec", ns, "ip", "addr", "add", f"{NS_IP}/24", "dev", ns_end),
                    ("ip", "netns", "exec", ns, "ip", "link", "set", ns_end, "up"),
                    ("ip", "netns", "exec", ns, "ip", "link", "set", "lo", "up")):
            r = sh(*cmd)
            if r.returncode != 0:
                pytest.skip(f"cannot set up the veth pair: {' '.join(cmd)}: {r.stderr.strip()}")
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
        assert max_difference(out, local(tmp_path / "local.ppm", *args)) <= 1
    finally:
        for p in procs:
            p.send_signal(signal.SIGTERM)
        for p in procs:
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
        log.close()

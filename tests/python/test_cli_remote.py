"""rendasunder-render as a remote client of a cluster: it asks the coordinator what it needs about a
dataset (a DatasetQuery: dims, spacing, bits, value range) instead of reading a local meta.json, so
it renders from an empty directory on another host (a network namespace, made by
test_cluster_hosts.py's fixture) and its pictures are the local render's (within 1 of 255, as the
other cluster-against-local tests)."""

import contextlib
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import zmq

from test_cluster import BIN, ENV, IMAGE, ct_head, free_port_pair, local, max_difference
from test_cluster_hosts import HOST_IP, namespace, stop  # noqa: F401 (a fixture)
from test_render_cli import fails_with


@contextlib.contextmanager
def served(data, log_path, bind="127.0.0.1"):
    """A coordinator bound at `bind` and one worker, serving the folder `data`: the client URL,
    once the worker has joined."""
    port = free_port_pair()
    log = open(log_path, "w")
    procs = [subprocess.Popen([str(BIN / "rendasunder-coordinator"), "--data", str(data),
                               "--port", str(port), "--bind", bind],
                              stdout=log, stderr=subprocess.STDOUT, env=ENV),
             subprocess.Popen([str(BIN / "rendasunder-worker"), "--coordinator",
                               f"tcp://{bind}:{port + 1}", "--data", str(data), "--host", bind,
                               "--threads", "1"], stdout=log, stderr=subprocess.STDOUT, env=ENV)]
    try:
        deadline = time.time() + 20
        while "worker joined" not in Path(log_path).read_text():
            assert time.time() < deadline, Path(log_path).read_text()
            time.sleep(0.1)
        yield f"tcp://{bind}:{port}"
    finally:
        stop(procs)
        log.close()


def render(*args, cwd, prefix=()):
    return subprocess.run([*prefix, str(BIN / "rendasunder-render"), *map(str, args)], cwd=cwd,
                          capture_output=True, text=True, env=ENV, timeout=120)


def test_renders_from_an_empty_directory_on_another_host(namespace, tmp_path):  # noqa: F811
    data = tmp_path / "data"
    data.mkdir()
    (data / "ct").symlink_to(ct_head())
    meta = json.loads((ct_head() / "meta.json").read_text())
    empty = tmp_path / "empty"
    empty.mkdir()
    there = ("ip", "netns", "exec", namespace)
    with served(data, tmp_path / "cluster.log", bind=HOST_IP) as url:
        listed = render("--coordinator", url, "--list-datasets", cwd=empty, prefix=there)
        assert listed.returncode == 0, listed.stderr
        x, y, z = meta["dims"]
        assert listed.stdout.splitlines() == [f"ct\t{x}x{y}x{z}\t8\t{meta['name']}"]

        args = ("--orbit", 40, 25, 1.8, "--size", "160x120", "--tf", "bone")
        r = render("--coordinator", url, "--dataset", "ct", "--timeout", 30, "--out", "ct.ppm",
                   *args, cwd=empty, prefix=there)
        assert r.returncode == 0, r.stderr + Path(tmp_path / "cluster.log").read_text()
        assert [p.name for p in empty.iterdir()] == ["ct.ppm"]  # it read nothing there
        # One worker holds every brick: the image partition, as the CLI's defaults ask.
        want = local(tmp_path / "local.ppm", *args, *IMAGE)
        assert max_difference(empty / "ct.ppm", want) <= 1

        unknown = render("--coordinator", url, "--dataset", "nope", "--out", "x.ppm", cwd=empty,
                         prefix=there)
        fails_with(unknown, "ERROR_CODE_UNKNOWN_DATASET", "unknown dataset 'nope'",
                   "--list-datasets")


def write_dataset(data, id, volume, name, spacing=(1, 1, 1)):
    """DATA/ID/{ID.raw, meta.json}, the plain raw layout; `volume` is indexed [z, y, x]."""
    folder = data / id
    folder.mkdir(parents=True)
    (folder / f"{id}.raw").write_bytes(volume.astype(volume.dtype.newbyteorder("<")).tobytes())
    (folder / "meta.json").write_text(json.dumps(
        {"name": name, "raw_file": f"{id}.raw", "dims": list(volume.shape[::-1]),
         "dtype": str(volume.dtype), "spacing_mm": list(spacing)}))
    return folder / "meta.json"


def test_a_16_bit_dataset_spans_its_presets_over_the_served_values(tmp_path):
    # The presets of 16-bit data span 0..the largest value present (the local render's
    # value_max): the cluster's answer carries it. Spanning 0..65535 instead, this volume of
    # values up to 4000 would render almost transparent.
    data = tmp_path / "data"
    z, y, x = np.mgrid[0:30, 0:40, 0:48].astype(float)
    blob = np.exp(-((x - 24) ** 2 / 200 + (y - 20) ** 2 / 120 + (z - 15) ** 2 / 60))
    meta16 = write_dataset(data, "wide16", (4000 * blob).astype("uint16"), "Sixteen bits",
                           spacing=(1, 1.5, 2))
    write_dataset(data, "a8", (250 * blob).astype("uint8"), "Eight bits")
    empty = tmp_path / "empty"
    empty.mkdir()
    with served(data, tmp_path / "cluster.log") as url:
        listed = render("--coordinator", url, "--list-datasets", cwd=empty)
        assert listed.returncode == 0, listed.stderr
        assert listed.stdout.splitlines() == ["a8\t48x40x30\t8\tEight bits",
                                              "wide16\t48x40x30\t16\tSixteen bits"]
        args = ("--orbit", 30, 20, 1.6, "--size", "96x72", "--tf", "bone")
        r = render("--coordinator", url, "--dataset", "wide16", "--out", "remote.ppm", *args,
                   cwd=empty)
        assert r.returncode == 0, r.stderr
    want = render("--meta", meta16, "--out", tmp_path / "local.ppm", *args, cwd=tmp_path)
    assert want.returncode == 0, want.stderr
    assert max_difference(empty / "remote.ppm", tmp_path / "local.ppm") <= 1
    pixels = np.frombuffer((tmp_path / "local.ppm").read_bytes()[-96 * 72 * 3:], np.uint8)
    assert pixels.max() > 100, "the picture is dark: the test would show nothing"


def test_a_dead_coordinator_is_a_clear_error_within_the_timeout(tmp_path):
    started = time.monotonic()
    r = render("--coordinator", f"tcp://127.0.0.1:{free_port_pair()}", "--list-datasets",
               "--timeout", 2, cwd=tmp_path)
    assert time.monotonic() - started < 10
    fails_with(r, "no answer from the cluster", "within 2 s")
    r = render("--coordinator", f"tcp://127.0.0.1:{free_port_pair()}", "--dataset", "ct",
               "--timeout", 2, "--out", "x.ppm", cwd=tmp_path)
    fails_with(r, "no answer from the cluster", "within 2 s")
    assert list(tmp_path.iterdir()) == []


def test_listing_needs_a_coordinator(tmp_path):
    fails_with(render("--synthetic", "blobs:16", "--list-datasets", cwd=tmp_path), "--coordinator")
    fails_with(render("--coordinator", "tcp://127.0.0.1:1", "--out", "x.png", cwd=tmp_path),
               "--dataset ID")


def test_a_refused_query_is_answered_under_its_own_id(tmp_path):
    # The coordinator's shell tells a query from a FrameRequest and answers it with a
    # DatasetReply, under the query's id even when it refuses it.
    sys.path.insert(0, str(BIN.parent / "python"))
    from rendasunder.v1 import render_pb2 as rpb
    (tmp_path / "data").mkdir()
    with served(tmp_path / "data", tmp_path / "cluster.log") as url:
        s = zmq.Context.instance().socket(zmq.DEALER)
        s.linger = 0
        s.connect(url)
        for dataset, code in (("../etc", rpb.ERROR_CODE_INVALID_REQUEST),
                              ("nope", rpb.ERROR_CODE_UNKNOWN_DATASET)):
            query = rpb.ClientRequest()
            query.dataset_query.request_id, query.dataset_query.dataset = 5, dataset
            s.send(query.SerializeToString())
            assert s.poll(5000), "no answer to a query"
            reply = rpb.DatasetReply.FromString(s.recv())
            assert (reply.request_id, reply.error.code) == (5, code), reply
            assert dataset in reply.error.message
        s.close()

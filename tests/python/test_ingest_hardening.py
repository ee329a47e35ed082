"""Ingestion against hostile input (issue 16, items 7 and 8, and the low items on ingestion): inputs
resolved off the gateway's event loop; the limit of two at once and the name check atomic across
concurrent POSTs; an NRRD's detached data file kept beside its header and a DICOM folder's links
kept inside the input root; a meta.json with a bad chunk or dims refused while the other datasets
are served; an ingester that fails, dies or misbehaves marked failed; finished ingestions bounded.

The REST tests run a real gateway process (no cluster: ingestion needs none); the catalogue and the
misbehaving ingesters run the gateway in process (gateway_inprocess.py)."""
from __future__ import annotations

import asyncio
import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import httpx
import numpy as np
import pytest

from gateway_harness import Gateway, free_port
from gateway_inprocess import gateway, write_datasets
from test_ingest import ENV, wait_for, write_dicom_series

INGESTIONS = "/api/v1/ingestions"


def run_ingest(*args, cwd=None) -> subprocess.CompletedProcess:
    """rendasunder-ingest, with a timeout short enough that a hang fails the test."""
    return subprocess.run([sys.executable, "-m", "ingest", *map(str, args)], capture_output=True,
                          text=True, env=ENV, cwd=cwd, timeout=60)


def one_error_line(r: subprocess.CompletedProcess) -> str:
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    return lines[0]


# -- NRRD detached data files -----------------------------------------------------------------------

def write_nhdr(path: Path, data_file: str, encoding="raw") -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(f"NRRD0004\ntype: uint8\ndimension: 3\nsizes: 4 4 4\nencoding: {encoding}\n"
                    f"data file: {data_file}\n\n")


def write_data(path: Path, encoding="raw") -> None:
    voxels = np.arange(64, dtype=np.uint8).tobytes()
    if encoding == "gzip":
        import gzip
        voxels = gzip.compress(voxels)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(voxels)


@pytest.mark.parametrize("encoding", ["raw", "gzip"])
def test_nrrd_data_file_beside_the_header_is_read(tmp_path, encoding):
    write_data(tmp_path / "in" / "sub" / "v.data", encoding)
    write_nhdr(tmp_path / "in" / "v.nhdr", "sub/v.data", encoding)
    r = run_ingest(tmp_path / "in" / "v.nhdr", "--out", tmp_path / "v")
    assert r.returncode == 0, r.stderr
    assert json.loads((tmp_path / "v" / "meta.json").read_text())["dims"] == [4, 4, 4]


def _nrrd_escapes():
    def absolute(t):
        return str(t / "secret.data"), "absolute path"

    def dotdot(t):
        return "../secret.data", "outside the header's folder"

    def link_out(t):
        (t / "in" / "link.data").symlink_to(t / "secret.data")
        return "link.data", "outside the header's folder"

    def fifo(t):  # pynrrd would open it and wait for a writer forever
        os.mkfifo(t / "in" / "pipe.data")
        return "pipe.data", "not a regular file"

    def pattern(t):
        return "v%03d.data 1 4 1", "several files"

    def listed(t):
        return "LIST", "several files"

    return [absolute, dotdot, link_out, fifo, pattern, listed]


@pytest.mark.parametrize("encoding", ["raw", "gzip"])
@pytest.mark.parametrize("case", _nrrd_escapes(), ids=lambda f: f.__name__)
def test_nrrd_data_file_out_of_its_folder_is_refused(tmp_path, case, encoding):
    write_data(tmp_path / "secret.data", encoding)
    (tmp_path / "in").mkdir()
    data_file, problem = case(tmp_path)
    write_nhdr(tmp_path / "in" / "v.nhdr", data_file, encoding)
    (tmp_path / "out").mkdir()
    line = one_error_line(run_ingest(tmp_path / "in" / "v.nhdr", "--out", tmp_path / "out" / "v"))
    assert "v.nhdr" in line and "data file" in line and problem in line, line
    assert list((tmp_path / "out").iterdir()) == []


# -- DICOM folders and the input root --------------------------------------------------------------

def series_with_a_link(tmp_path: Path, target_folder: Path) -> Path:
    """A 4-slice series in in/series whose last slice is a link into `target_folder`."""
    v = np.arange(4 * 6 * 6, dtype=np.int16).reshape(4, 6, 6)
    files = write_dicom_series(tmp_path / "made", v, names=[f"s{k}.dcm" for k in range(4)])
    (tmp_path / "in" / "series").mkdir(parents=True)
    for f in files[:3]:
        f.rename(tmp_path / "in" / "series" / f.name)
    target_folder.mkdir(parents=True, exist_ok=True)
    files[3].rename(target_folder / "s3.dcm")
    (tmp_path / "in" / "series" / "s3.dcm").symlink_to(target_folder / "s3.dcm")
    return tmp_path / "in" / "series"


def test_dicom_link_out_of_the_root_is_not_followed(tmp_path):
    series = series_with_a_link(tmp_path, tmp_path / "elsewhere")
    (tmp_path / "out").mkdir()
    line = one_error_line(run_ingest(series, "--root", tmp_path / "in", "--out", tmp_path / "out" / "d"))
    assert "s3.dcm" in line and "outside the input root" in line and "not followed" in line, line
    assert list((tmp_path / "out").iterdir()) == []
    # an input itself outside the root
    line = one_error_line(run_ingest(tmp_path / "elsewhere", "--root", tmp_path / "in",
                                     "--out", tmp_path / "out" / "d"))
    assert "elsewhere" in line and "outside the input root" in line, line


def test_dicom_link_inside_the_root_is_followed(tmp_path):
    series = series_with_a_link(tmp_path, tmp_path / "in" / "other")
    r = run_ingest(series, "--root", tmp_path / "in", "--out", tmp_path / "d")
    assert r.returncode == 0, r.stderr
    assert json.loads((tmp_path / "d" / "meta.json").read_text())["dims"] == [6, 6, 4]


def test_inputs_from_stdin(tmp_path):
    np.zeros(64, np.uint8).tofile(tmp_path / "a b.raw")
    r = subprocess.run([sys.executable, "-m", "ingest", "--inputs-from", "-", "--dims", "4", "4",
                        "4", "--dtype", "uint8", "--out", str(tmp_path / "s")],
                       input=os.fsencode(tmp_path / "a b.raw") + b"\0", capture_output=True,
                       env=ENV, timeout=60)
    assert r.returncode == 0, r.stderr


# -- the gateway as a process -------------------------------------------------------------------------

@pytest.fixture(scope="module")
def gw(tmp_path_factory):
    work = tmp_path_factory.mktemp("ingest_hardening")
    write_datasets(work / "data")
    (work / "data" / "incoming").mkdir()
    np.arange(8 * 8 * 8, dtype=np.uint8).tofile(work / "data" / "incoming" / "v.raw")
    g = Gateway(work, f"tcp://127.0.0.1:{free_port()}", work / "data", wait_ready=False)
    g.work, g.data = work, work / "data"
    yield g
    g.stop()


RAW = {"inputs": ["incoming/v.raw"], "dims": [8, 8, 8], "dtype": "uint8"}


def wait_all(gw) -> list[dict]:
    """Every ingestion, once none is running."""
    for i in gw.get(INGESTIONS).json()["ingestions"]:
        wait_for(gw, f"{INGESTIONS}/{i['id']}")
    return gw.get(INGESTIONS).json()["ingestions"]


def post_at_once(gw, bodies: list[dict]) -> list[httpx.Response]:
    """The POSTs all in flight together, each on its own connection."""
    async def all_of_them():
        async with httpx.AsyncClient(base_url=gw.url, timeout=60,
                                     limits=httpx.Limits(max_connections=len(bodies))) as c:
            return await asyncio.gather(*(c.post(INGESTIONS, json=b) for b in bodies))
    return asyncio.run(all_of_them())


def test_concurrent_posts_of_one_name_accept_one(gw):
    answers = post_at_once(gw, [{"name": "twin", **RAW}] * 20)
    statuses = sorted(r.status_code for r in answers)
    assert statuses == [202] + [409] * 19, [r.text for r in answers]
    assert all(r.json()["error"]["code"] == "conflict" and "twin" in r.json()["error"]["message"]
               for r in answers if r.status_code == 409)
    assert [i["state"] for i in wait_all(gw) if i["name"] == "twin"] == ["done"]
    assert gw.post(INGESTIONS, {"name": "twin", **RAW}).status_code == 409  # now it exists


def test_concurrent_posts_beyond_the_limit_get_429(gw):
    answers = post_at_once(gw, [{"name": f"many{k}", **RAW} for k in range(10)])
    statuses = sorted(r.status_code for r in answers)
    assert statuses == [202] * 2 + [429] * 8, [r.text for r in answers]
    assert all(r.json()["error"]["code"] == "rate_limited" for r in answers if r.status_code == 429)
    finished = [i for i in wait_all(gw) if i["name"].startswith("many")]
    assert [i["state"] for i in finished] == ["done", "done"]


def test_the_event_loop_answers_while_inputs_are_resolved(gw):
    """Resolving a long list of inputs, each through a chain of 500 links, takes seconds of file
    system work; /healthz answers all the while. The last input is refused, after the others."""
    chain = gw.data / "chain"
    if not chain.exists():
        chain.mkdir()
        for k in range(500):
            (chain / f"l{k}").symlink_to(f"l{k + 1}")
    outcome = {}

    def post():
        t0 = time.monotonic()
        outcome["response"] = gw.post(INGESTIONS, {"name": "slow",
                                                   "inputs": ["chain/l0"] * 1500 + ["../out"]})
        outcome["seconds"] = time.monotonic() - t0

    poster = threading.Thread(target=post)
    poster.start()
    time.sleep(0.3)  # the POST is being resolved
    latencies = []
    while poster.is_alive():
        t0 = time.monotonic()
        assert httpx.get(gw.url + "/healthz", timeout=30).status_code == 200
        latencies.append(time.monotonic() - t0)
        time.sleep(0.05)
    poster.join()
    r = outcome["response"]
    assert r.status_code == 400 and "outside the data directory" in r.json()["error"]["message"], r.text
    seconds = outcome["seconds"]
    assert seconds > 1.5, f"resolving took {seconds:.1f} s: too fast to show anything"
    # Blocked, the loop would answer only once the POST is done: in about `seconds`.
    assert latencies and max(latencies) < min(1.0, seconds / 3), (
        f"/healthz took up to {max(latencies):.2f} s while a POST of {outcome['seconds']:.1f} s was resolved")


def test_inputs_that_cannot_be_resolved_are_refused(gw):
    loop = gw.data / "loop"
    if not loop.is_symlink():
        loop.symlink_to("loop")
    long = gw.data / "long"
    if not long.exists():  # longer than the resolver's recursion allows
        long.mkdir()
        for k in range(2000):
            (long / f"l{k}").symlink_to(f"l{k + 1}")
    for given, problem in [("loop", "cannot be resolved"), ("long/l0", "cannot be resolved"),
                           ("incoming/\ud800.raw", "not a valid file name"),
                           ("incoming/\udcff.raw", "not a valid file name")]:  # bytes 0xff
        body = json.dumps({"name": "unresolved", "inputs": [given]})  # a lone surrogate as \ud800
        r = httpx.post(gw.url + INGESTIONS, content=body, timeout=60,
                       headers={"content-type": "application/json"})
        assert r.status_code == 400, (given, r.text)
        assert r.json()["error"]["code"] == "invalid_request" and problem in r.json()["error"]["message"]
    assert gw.get("/healthz").status_code == 200


def test_a_hundred_thousand_inputs_reach_the_ingester(gw):
    """More inputs than a command line holds: given on stdin, the ingester names the first missing."""
    inputs = [f"incoming/m{k:06d}" for k in range(100_000)]
    r = gw.post(INGESTIONS, {"name": "crowd", "inputs": inputs})
    assert r.status_code == 202, r.text[:300]
    failed = wait_for(gw, r.headers["location"], timeout=120)
    assert failed["state"] == "failed" and failed["error"] == "incoming/m000000: no such file or directory"
    assert failed["inputs"] == inputs[:100] and failed["input_count"] == 100_000  # memory stays small


def test_rest_refuses_files_that_lead_out_of_the_data_directory(gw):
    incoming = gw.data / "incoming"
    write_data(gw.work / "secret.data")
    write_nhdr(incoming / "abs.nhdr", str(gw.work / "secret.data"))
    write_nhdr(incoming / "up.nhdr", "../../secret.data")
    cases = [("abs", ["incoming/abs.nhdr"], "absolute path"),
             ("up", ["incoming/up.nhdr"], "outside the header's folder")]
    series = incoming / "series"
    if not series.exists():
        v = np.zeros((3, 6, 6), np.int16)
        files = write_dicom_series(gw.work / "dicom", v, names=["a.dcm", "b.dcm", "c.dcm"])
        series.mkdir()
        for f in files[:2]:
            f.rename(series / f.name)
        (series / "c.dcm").symlink_to(files[2])  # out of the data directory
    cases.append(("series", ["incoming/series"], "outside the input root"))
    for name, inputs, problem in cases:
        r = gw.post(INGESTIONS, {"name": name, "inputs": inputs})
        assert r.status_code == 202, r.text
        failed = wait_for(gw, r.headers["location"])
        assert failed["state"] == "failed" and problem in failed["error"], failed
        assert failed["error"].startswith(inputs[0]), failed
        assert not (gw.data / name).exists()


# -- the catalogue: meta.json ---------------------------------------------------------------------------

def store_meta(**change) -> dict:
    meta = {"format": "rendasunder-store/1", "dims": [8, 8, 8], "dtype": "uint8",
            "spacing_mm": [1, 1, 1], "chunk": 32, "value_max": 255,
            "levels": [{"dims": [8, 8, 8], "spacing_mm": [1, 1, 1], "file": "level0.chunks",
                        "ranges": "level0.ranges"}],
            "histogram": {"bins": 256, "range": [0, 256], "counts": [0] * 256}}
    meta.update(change)
    return {k: v for k, v in meta.items() if v is not None}


BAD_META = {
    "chunk_0": (store_meta(chunk=0), "'chunk'"),
    "chunk_negative": (store_meta(chunk=-32), "'chunk'"),
    "chunk_not_a_power_of_two": (store_meta(chunk=3), "'chunk'"),
    "chunk_a_string": (store_meta(chunk="32"), "'chunk'"),
    "chunk_a_float": (store_meta(chunk=32.0), "'chunk'"),
    "chunk_true": (store_meta(chunk=True), "'chunk'"),
    "chunk_huge": (store_meta(chunk=1 << 40), "'chunk'"),
    "chunk_missing": (store_meta(chunk=None), "'chunk'"),
    "dims_too_long": ({"raw_file": "volume.raw", "dims": [40000, 2, 2]}, "dims"),
    "dims_too_many_voxels": ({"raw_file": "volume.raw", "dims": [32768] * 3}, "2^36"),
    "dims_floats": ({"raw_file": "volume.raw", "dims": [8.0, 8, 8]}, "dims"),
    "dtype_a_list": ({"raw_file": "volume.raw", "dims": [8, 8, 8], "dtype": []}, "dtype"),
    "level_file_out_of_the_folder": (store_meta(levels=[{"dims": [8, 8, 8], "file": "../ct/level0.chunks",
                                                         "ranges": "x"}]), "dataset folder"),
    "nested_too_deeply": ("[" * 100_000, "nested"),
}


@pytest.mark.parametrize("case", BAD_META)
def test_bad_meta_json_is_refused_and_the_others_served(tmp_path, case):
    meta, problem = BAD_META[case]
    write_datasets(tmp_path / "data")
    bad = tmp_path / "data" / "bad"
    bad.mkdir()
    (bad / "meta.json").write_text(meta if isinstance(meta, str) else json.dumps(meta))
    (bad / "level0.chunks").write_bytes(bytes(32 ** 3))  # what chunk 32 would need
    (bad / "volume.raw").write_bytes(bytes(40000 * 2 * 2))  # what the long dims would need
    (tmp_path / "data" / "ct" / "level0.chunks").write_bytes(bytes(32 ** 3))  # for the "../ct" case
    with gateway(tmp_path) as (client, _):
        r = client.get("/api/v1/datasets")
        assert r.status_code == 200 and {d["id"] for d in r.json()["datasets"]} == {"ct", "blob"}
        r = client.get("/api/v1/datasets/bad")
        assert r.status_code == 404 and r.json()["error"]["code"] == "unknown_dataset", r.text
        assert problem in r.json()["error"]["message"], r.text
        assert client.get("/api/v1/datasets/ct").status_code == 200


# -- ingesters that fail, die or misbehave (in process) ---------------------------------------------

def until_finished(client, location: str, timeout=60) -> dict:
    deadline = time.time() + timeout
    while time.time() < deadline:
        out = client.get(location).json()
        if out["state"] != "running":
            return out
        time.sleep(0.05)
    raise TimeoutError(f"{location} still running after {timeout} s")


# Programs run in the ingester's place: each reads its stdin, then does one wrong thing.
MISBEHAVING = {
    "a_line_longer_than_the_reader_takes": (
        "import sys; sys.stdin.read(); print('x' * 1_000_000, flush=True)",
        "the dataset is not served: unknown dataset 'odd'"),
    "exit_0_writing_nothing": ("import sys; sys.stdin.read()", "the dataset is not served"),
    "killed": ("import os, signal, sys; sys.stdin.read(); os.kill(os.getpid(), signal.SIGKILL)",
               "killed by SIGKILL"),
    "a_flood_on_stderr": ("import sys; sys.stdin.read(); sys.stderr.write('noise\\n' * 5_000_000);"
                          " sys.stderr.write('rendasunder-ingest: error: the last word\\n'); sys.exit(2)",
                          "the last word"),
    "stdin_closed_at_once": ("import os, sys; os.close(0); sys.exit(3)", "exit status 3"),
}


@pytest.mark.parametrize("case", MISBEHAVING)
def test_an_ingester_that_misbehaves_is_marked_failed(tmp_path, case):
    program, problem = MISBEHAVING[case]
    with gateway(tmp_path) as (client, _):
        ingestions = client.app.state.ingestions
        ingestions.command = [sys.executable, "-c", program]
        r = client.post(INGESTIONS, json={"name": "odd", "inputs": ["x" * 200] * 10_000})
        assert r.status_code == 202, r.text
        out = until_finished(client, r.headers["location"])
        assert out["state"] == "failed" and problem in out["error"], out
        # it holds no place: two more may run
        assert client.post(INGESTIONS, json={"name": "next1", "inputs": ["x"]}).status_code == 202
        assert client.post(INGESTIONS, json={"name": "next2", "inputs": ["x"]}).status_code == 202


def test_finished_ingestions_are_bounded(tmp_path):
    with gateway(tmp_path) as (client, _):
        client.app.state.ingestions.keep_finished = 3
        locations = []
        for k in range(5):
            r = client.post(INGESTIONS, json={"name": f"gone{k}", "inputs": ["missing.nii"]})
            assert r.status_code == 202, r.text
            assert until_finished(client, r.headers["location"])["state"] == "failed"
            locations.append(r.headers["location"])
        listed = [i["name"] for i in client.get(INGESTIONS).json()["ingestions"]]
        assert listed == ["gone2", "gone3", "gone4"]
        assert [client.get(loc).status_code for loc in locations] == [404, 404, 200, 200, 200]

"""`make run`'s script: the whole service comes up on the given port, answers /readyz with the
bundled dataset loaded, and every process it started stops on SIGTERM."""
import os
import signal
import subprocess
import time

import httpx

from gateway_harness import ROOT, free_port
from test_cluster import ct_head, free_port_pair


def test_run_starts_everything_and_stops_everything(tmp_path):
    data = tmp_path / "data"
    data.mkdir()
    (data / "invesalius_cranium_ct").symlink_to(ct_head())
    port, coordinator = free_port(), free_port_pair()
    env = {**os.environ, "PORT": str(port), "COORDINATOR_PORT": str(coordinator),
           "RENDASUNDER_DATA": str(data), "RENDASUNDER_DB": str(tmp_path / "db.sqlite3"),
           "RENDASUNDER_JOBS": str(tmp_path / "jobs")}
    log = open(tmp_path / "run.log", "w+")
    run = subprocess.Popen(["bash", "scripts/run.sh"], cwd=ROOT, env=env, stdout=log,
                           stderr=subprocess.STDOUT, start_new_session=True)
    try:
        deadline = time.time() + 90
        while f"open http://127.0.0.1:{port}/" not in (tmp_path / "run.log").read_text():
            assert run.poll() is None and time.time() < deadline, (tmp_path / "run.log").read_text()
            time.sleep(0.3)
        # Ready, and no more said without the token (the dataset's id is for operators); the
        # snapshot below shows the bundled dataset loaded.
        ready = httpx.get(f"http://127.0.0.1:{port}/readyz").json()
        assert ready == {"ready": True}
        r = httpx.get(f"http://127.0.0.1:{port}/api/v1/datasets/invesalius_cranium_ct/snapshot?width=64&height=48")
        assert r.status_code == 200 and r.content[:4] == b"\x89PNG"
    finally:
        run.send_signal(signal.SIGTERM)
        run.wait(timeout=30)
    # Nothing it started is left: the gateway, the coordinator, the workers.
    time.sleep(0.5)
    left = subprocess.run(["pgrep", "-f", f"--port {port}|tcp://127.0.0.1:{coordinator + 1}|--port {coordinator}"],
                          capture_output=True, text=True).stdout.split()
    assert not left, (tmp_path / "run.log").read_text()
    log.close()

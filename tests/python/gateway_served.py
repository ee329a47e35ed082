"""The gateway app in this process, served by uvicorn on a loopback socket as `python -m gateway`
serves it, over a real render cluster (rendasunder-cluster over the small datasets of
gateway_inprocess.py) reached through a relay that can record the coordinator's replies or
answer in its place. What the gateway logs is watched for errors. For the fuzz targets
(test_fuzz_gateway.py): real sockets and real close codes, with the gateway's state at hand."""
from __future__ import annotations

import contextlib
import logging
import subprocess
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import uvicorn
import zmq

from gateway_harness import BUILD, free_port, rpb
from gateway_inprocess import config, create_app
from test_cluster import free_port_pair


class LogWatch(logging.Handler):
    """Every record of WARNING and above; `problems()`: those that say the gateway failed (an
    error, or any traceback)."""

    def __init__(self):
        super().__init__(logging.WARNING)
        self.records: list[logging.LogRecord] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.records.append(record)

    def problems(self, since: int = 0) -> list[str]:
        """The records since the `since`th that say the gateway failed, each with its exception."""
        return [f"{r.name} {r.levelname}: {r.getMessage()}" +
                (f" ({r.exc_info[0].__name__}: {str(r.exc_info[1])[:200]})" if r.exc_info else "")
                for r in self.records[since:] if r.levelno >= logging.ERROR or r.exc_info]


class Relay:
    """The address the gateway knows as its coordinator: a ROUTER on a thread that either
    forwards each request to the real coordinator and its reply back, recording both (`answer`
    None), or answers itself: `answer(request)` gives the messages to send back, any bytes."""

    def __init__(self, upstream: str):
        self.upstream = upstream
        self.port = free_port()
        self.url = f"tcp://127.0.0.1:{self.port}"
        self.answer: Callable[[rpb.FrameRequest], list[bytes]] | None = None
        self.requests: list[bytes] = []  # as forwarded
        self.replies: list[bytes] = []   # the coordinator's, as it sent them
        self._asked: list[bytes] = []    # the test's own requests, for the coordinator
        self._asked_ids: set[int] = set()
        self._stop = False
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def ask(self, request: rpb.FrameRequest, timeout_s: float = 10) -> rpb.FrameResult:
        """The coordinator's reply to a request of the test's own (recorded in `replies`)."""
        n = len(self.replies)
        self._asked_ids.add(request.request_id)
        self._asked.append(request.SerializeToString())
        deadline = time.time() + timeout_s
        while time.time() < deadline:
            for data in self.replies[n:]:
                result = rpb.FrameResult.FromString(data)
                if result.request_id == request.request_id:
                    return result
            time.sleep(0.01)
        raise TimeoutError(f"no reply to request {request.request_id}")

    def stop(self) -> None:
        self._stop = True
        self._thread.join()

    def _run(self) -> None:
        ctx = zmq.Context.instance()
        front, back = ctx.socket(zmq.ROUTER), ctx.socket(zmq.DEALER)
        for s in (front, back):
            s.setsockopt(zmq.LINGER, 0)
        front.bind(self.url)
        back.connect(self.upstream)
        poller = zmq.Poller()
        poller.register(front, zmq.POLLIN)
        poller.register(back, zmq.POLLIN)
        peer = None
        try:
            while not self._stop:
                while self._asked:
                    back.send(self._asked.pop(0))
                for s, _ in poller.poll(20):
                    if s is front:
                        peer, data = front.recv_multipart()
                        if self.answer is None:
                            self.requests.append(data)
                            back.send(data)
                        else:
                            for out in self.answer(rpb.FrameRequest.FromString(data)):
                                front.send_multipart([peer, out])
                    else:
                        data = back.recv()
                        self.replies.append(data)
                        mine = rpb.FrameResult.FromString(data).request_id in self._asked_ids
                        if peer is not None and self.answer is None and not mine:
                            front.send_multipart([peer, data])
        finally:
            front.close(0)
            back.close(0)


@dataclass
class Served:
    url: str
    ws_url: str
    relay: Relay
    service: object  # the app's gateway.service.Service
    log: LogWatch


@contextlib.contextmanager
def served(work: Path, **overrides):
    """A cluster of two workers, a relay in front of its coordinator and the gateway app (its
    Config changed by `overrides`) on a free port; all stopped after."""
    cfg = config(work, **overrides)
    port = free_port_pair()
    log_path = work / f"cluster_{port}.log"
    with open(log_path, "w") as cluster_log:
        cluster = subprocess.Popen(
            [str(BUILD / "bin" / "rendasunder-cluster"), "--workers", "2", "--threads", "1",
             "--data", str(cfg.data_dir), "--port", str(port)],
            stdout=cluster_log, stderr=subprocess.STDOUT)
    watch = LogWatch()
    logging.getLogger().addHandler(watch)
    relay = server = thread = None
    try:
        deadline = time.time() + 30
        while log_path.read_text().count("worker joined") < 2:
            if time.time() > deadline or cluster.poll() is not None:
                raise RuntimeError("cluster did not come up:\n" + log_path.read_text())
            time.sleep(0.05)
        relay = Relay(f"tcp://127.0.0.1:{port}")
        cfg.coordinator = relay.url
        app = create_app(cfg)
        http = free_port()
        # As __main__ runs it (ws_max_size); log_config None: uvicorn's records reach the watch.
        server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=http, ws_max_size=1 << 20,
                                               log_config=None, access_log=False))
        thread = threading.Thread(target=server.run, daemon=True)
        thread.start()
        deadline = time.time() + 30
        while not (server.started and app.state.service.ready):
            if time.time() > deadline or not thread.is_alive():
                raise RuntimeError("the gateway did not become ready")
            time.sleep(0.02)
        yield Served(f"http://127.0.0.1:{http}", f"ws://127.0.0.1:{http}/ws", relay,
                     app.state.service, watch)
    finally:
        if server is not None:
            server.should_exit = True
            thread.join(timeout=15)
        if relay is not None:
            relay.stop()
        cluster.terminate()
        cluster.wait(timeout=15)
        logging.getLogger().removeHandler(watch)

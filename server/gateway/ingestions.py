"""Dataset ingestion over REST: POST /api/v1/ingestions runs rendasunder-ingest (`python -m
ingest`, server/ingest/) as a subprocess that writes a brick store into the data directory, and
GET /api/v1/ingestions/{id} follows it through the JSON progress lines it prints.

Inputs are paths relative to the data directory and must stay inside it, symlinks resolved; the
ingester is given the data directory as its input root, so the files a DICOM folder holds stay
inside it too. Resolving the inputs is file system work (a long list, deep links, a slow disk),
so it runs in a thread, never on the event loop. A POST first claims its name and one of the
MAX_RUNNING places, with no await between the checks and the claim, so concurrent POSTs cannot
both pass them; the claim is let go if the inputs are refused.

The ingester runs in the data directory, so its one-line error names the file as the client gave
it; it reads the inputs from stdin, which holds any number of them (a command line holds ~2 MB).
Ingestions live in the gateway's memory, the running ones and the last KEEP_FINISHED finished
ones, each with its first INPUTS_SHOWN inputs and their count. A gateway that stops ends the
running ones with SIGTERM, on which the ingester removes its partial folder (the new dataset
appears only once complete). Whatever ends an ingestion, it ends done or failed, never running.
"""
from __future__ import annotations

import asyncio
import json
import logging
import os
import signal
import sys
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path

from .datasets import check_id
from .errors import ApiError, invalid, not_found
from .models import IngestionBody
from .protocol import render
from .service import Service
from .store import conflict

log = logging.getLogger("rendasunder.gateway")

SERVER_DIR = Path(__file__).resolve().parents[1]  # where the ingest package lives
MAX_RUNNING = 2  # conversions at once: each takes a core and a few slabs of memory
KEEP_FINISHED = 100  # finished ingestions still answered by GET; older ones are forgotten
STDERR_KEPT = 64 << 10  # of the ingester's stderr, the end: its last line is the error
INPUTS_SHOWN = 100  # of an ingestion's inputs, those it keeps and shows (with their count)
ERROR_PREFIX = "rendasunder-ingest: error: "


@dataclass
class Ingestion:
    id: str
    name: str
    inputs: list[str]  # the first INPUTS_SHOWN
    input_count: int
    state: str = "running"  # running | done | failed
    stage: str = "starting"
    done: int = 0
    total: int = 0
    error: str | None = None
    created: float = field(default_factory=time.time)
    finished: float | None = None
    proc: asyncio.subprocess.Process | None = None

    def describe(self) -> dict:
        out = {"id": self.id, "name": self.name, "inputs": self.inputs,
               "input_count": self.input_count, "state": self.state,
               "stage": self.stage, "done": self.done, "total": self.total,
               "progress": 1.0 if self.state == "done" else self.done / self.total if self.total else 0.0,
               "error": self.error, "created": self.created, "finished": self.finished}
        if self.state == "done":
            out["dataset"] = f"/api/v1/datasets/{self.name}"
        return out


def _resolve_error(given: str, root: Path) -> str | None:
    """Why an input is refused, or None: the file system work of a POST, run in a thread."""
    shown = given[:200].encode("utf-8", "backslashreplace").decode()  # a lone surrogate escaped
    try:
        given.encode("utf-8")
    except UnicodeEncodeError:  # could be neither a file name nor in a JSON answer
        return f"input '{shown}' is not a valid file name (not UTF-8)"
    if Path(given).is_absolute() or given.startswith("~"):
        return f"input '{shown}' must be a path relative to the data directory"
    try:
        real = (root / given).resolve()
    except (OSError, RuntimeError, RecursionError):  # a loop, or a chain of links too long
        return f"input '{shown}' cannot be resolved (a loop of symbolic links?)"
    if not real.is_relative_to(root):
        return f"input '{shown}' is outside the data directory"
    return None


class Ingestions:
    # The program run for an ingestion, before its arguments.
    command = [sys.executable, "-m", "ingest"]

    def __init__(self, service: Service):
        self.service = service
        self.data_dir = service.config.data_dir
        self.keep_finished = KEEP_FINISHED
        self._by_id: dict[str, Ingestion] = {}  # in the order they were created
        self._claimed: set[str] = set()  # names of POSTs still checking their inputs
        self._tasks: set[asyncio.Task] = set()

    async def stop(self) -> None:
        for ing in self._by_id.values():
            if ing.state == "running" and ing.proc and ing.proc.returncode is None:
                ing.proc.terminate()
        if self._tasks:
            await asyncio.wait(self._tasks, timeout=10)

    def _claim(self, name: str) -> None:
        """Takes the name and a place among the MAX_RUNNING, or refuses. Synchronous: the checks
        and the claim happen with nothing else running in between."""
        running = [i for i in self._by_id.values() if i.state == "running"]
        if name in self._claimed or any(i.name == name for i in running):
            raise conflict(f"dataset '{name}' is already being ingested")
        if len(running) + len(self._claimed) >= MAX_RUNNING:
            raise ApiError(render.ERROR_CODE_RATE_LIMITED,
                           f"{MAX_RUNNING} ingestions are running; try again when one has finished")
        self._claimed.add(name)

    def _check_files(self, name: str, inputs: list[str]) -> None:
        """The inputs stay inside the data directory and the name is free on disk (in a thread)."""
        if (self.data_dir / name).exists() or (self.data_dir / name).is_symlink():
            raise conflict(f"dataset '{name}' already exists")
        root = self.data_dir.resolve()
        for given in inputs:
            if not isinstance(given, str) or not given or "\0" in given:
                raise invalid("an input must be a non-empty path")
            why = _resolve_error(given, root)
            if why:
                raise invalid(why)
        self.data_dir.mkdir(parents=True, exist_ok=True)

    def _arguments(self, body: IngestionBody) -> list[str]:
        args = ["--out", body.name, "--progress-json", "--quiet", "--root", ".", "--inputs-from", "-"]
        if body.bits:
            args += ["--bits", str(body.bits)]
        if body.labels:
            args.append("--labels")
        if body.window:
            args += ["--window", *map(str, body.window)]
        if body.dims or body.dtype:
            args += ["--endian", body.endian, "--header-bytes", str(body.header_bytes)]
            args += ["--dims", *map(str, body.dims)] if body.dims else []
            args += ["--dtype", body.dtype] if body.dtype else []
            args += ["--spacing", *map(str, body.spacing)] if body.spacing else []
        return args

    async def create(self, body: IngestionBody) -> dict:
        name = check_id(body.name, "dataset")
        self._claim(name)
        try:
            await asyncio.to_thread(self._check_files, name, body.inputs)
            env = {**os.environ, "PYTHONPATH": os.pathsep.join(
                [str(SERVER_DIR), *filter(None, [os.environ.get("PYTHONPATH")])])}
            ing = Ingestion(uuid.uuid4().hex, name, body.inputs[:INPUTS_SHOWN], len(body.inputs))
            try:
                ing.proc = await asyncio.create_subprocess_exec(
                    *self.command, *self._arguments(body), cwd=self.data_dir, env=env,
                    stdin=asyncio.subprocess.PIPE, stdout=asyncio.subprocess.PIPE,
                    stderr=asyncio.subprocess.PIPE)
            except OSError as e:  # no process to be had: too many, out of memory
                log.warning("ingestion of '%s' could not start: %s", name, e)
                raise ApiError(render.ERROR_CODE_UNAVAILABLE, f"the ingester could not start: {e.strerror}")
            self._by_id[ing.id] = ing
        finally:
            self._claimed.discard(name)
        task = asyncio.create_task(self._follow(ing, body.inputs))
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)
        log.info("ingestion %s: dataset '%s' from %d input(s)", ing.id, name, ing.input_count)
        return ing.describe()

    def get(self, iid: str) -> dict:
        ing = self._by_id.get(iid)
        if ing is None:
            raise not_found(f"no ingestion '{iid[:64]}'")
        return ing.describe()

    def all(self) -> list[dict]:
        return [i.describe() for i in sorted(self._by_id.values(), key=lambda i: i.created)]

    async def _follow(self, ing: Ingestion, inputs: list[str]) -> None:
        """Feeds the inputs, reads the progress and the end of stderr, and records the outcome;
        anything that goes wrong on the way fails the ingestion rather than leaving it running."""
        proc = ing.proc
        try:
            _, _, err = await asyncio.gather(_feed(proc, inputs), self._progress(ing),
                                             _tail(proc.stderr, STDERR_KEPT))
            rc = await proc.wait()
            if rc == 0:
                problem = await asyncio.to_thread(self._unserved, ing.name)
                self._end(ing, "failed" if problem else "done", problem)
            else:
                lines = [ln for ln in err.decode(errors="replace").splitlines() if ln.strip()]
                if rc < 0:
                    why = f"the ingester was killed by {signal.Signals(-rc).name}"
                else:
                    why = lines[-1].removeprefix(ERROR_PREFIX) if lines else f"exit status {rc}"
                self._end(ing, "failed", why)
        except Exception as e:
            log.exception("ingestion %s: lost track of the ingester", ing.id)
            self._end(ing, "failed", f"the gateway lost track of the ingester ({type(e).__name__})")
        finally:
            if ing.state == "running":  # cancelled: the gateway is stopping
                self._end(ing, "failed", "the gateway stopped during the ingestion")
            if proc.returncode is None:
                proc.kill()

    async def _progress(self, ing: Ingestion) -> None:
        stream = ing.proc.stdout
        while True:
            try:
                line = await stream.readline()
            except ValueError:  # a line beyond the stream's limit: not a progress line
                continue
            if not line:
                return
            try:
                step = json.loads(line)
                ing.done, ing.total, ing.stage = int(step["done"]), int(step["total"]), str(step["stage"])
            except (ValueError, KeyError, TypeError):
                pass

    def _unserved(self, name: str) -> str | None:
        """After a clean exit, why the new dataset is not served, or None (in a thread)."""
        self.service.datasets.refresh()
        try:
            self.service.datasets.get(name)
        except ApiError as e:
            return f"the ingester ended, but the dataset is not served: {e.message}"
        return None

    def _end(self, ing: Ingestion, state: str, error: str | None) -> None:
        ing.state, ing.error, ing.finished = state, error, time.time()
        if state == "done":
            ing.stage = "done"
            log.info("ingestion %s: dataset '%s' is ready", ing.id, ing.name)
        else:
            log.info("ingestion %s failed: %s", ing.id, error)
        finished = [i.id for i in self._by_id.values() if i.state != "running"]
        for iid in finished[:max(0, len(finished) - self.keep_finished)]:
            del self._by_id[iid]


async def _feed(proc: asyncio.subprocess.Process, inputs: list[str]) -> None:
    """The inputs on the ingester's stdin, NUL-separated."""
    try:
        proc.stdin.write(b"\0".join(os.fsencode(p) for p in inputs))
        await proc.stdin.drain()
        proc.stdin.close()
    except (BrokenPipeError, ConnectionResetError):
        pass  # it ended before reading them: its exit status says why


async def _tail(stream: asyncio.StreamReader, keep: int) -> bytes:
    """A stream read to its end, keeping only its last `keep` bytes."""
    kept = b""
    while chunk := await stream.read(1 << 16):
        kept = (kept + chunk)[-keep:]
    return kept

"""Dataset ingestion over REST: POST /api/v1/ingestions runs rendasunder-ingest (`python -m
ingest`, server/ingest/) as a subprocess that writes a brick store into the data directory, and
GET /api/v1/ingestions/{id} follows it through the JSON progress lines it prints.

Inputs are paths relative to the data directory and must stay inside it, symlinks resolved. The
ingester runs in the data directory, so its one-line error names the file as the client gave it.
Ingestions live in the gateway's memory: a gateway that stops ends the running ones with SIGTERM,
on which the ingester removes its partial folder (the new dataset appears only once complete).
"""
from __future__ import annotations

import asyncio
import json
import logging
import os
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
ERROR_PREFIX = "rendasunder-ingest: error: "


@dataclass
class Ingestion:
    id: str
    name: str
    inputs: list[str]
    state: str = "running"  # running | done | failed
    stage: str = "starting"
    done: int = 0
    total: int = 0
    error: str | None = None
    created: float = field(default_factory=time.time)
    finished: float | None = None
    proc: asyncio.subprocess.Process | None = None

    def describe(self) -> dict:
        out = {"id": self.id, "name": self.name, "inputs": self.inputs, "state": self.state,
               "stage": self.stage, "done": self.done, "total": self.total,
               "progress": 1.0 if self.state == "done" else self.done / self.total if self.total else 0.0,
               "error": self.error, "created": self.created, "finished": self.finished}
        if self.state == "done":
            out["dataset"] = f"/api/v1/datasets/{self.name}"
        return out


class Ingestions:
    def __init__(self, service: Service):
        self.service = service
        self.data_dir = service.config.data_dir
        self._by_id: dict[str, Ingestion] = {}
        self._tasks: set[asyncio.Task] = set()

    async def stop(self) -> None:
        for ing in self._by_id.values():
            if ing.state == "running" and ing.proc and ing.proc.returncode is None:
                ing.proc.terminate()
        if self._tasks:
            await asyncio.wait(self._tasks, timeout=10)

    def inside(self, given: str) -> str:
        """An input path, checked to stay inside the data directory."""
        if not isinstance(given, str) or not given or "\0" in given:
            raise invalid("an input must be a non-empty path")
        if Path(given).is_absolute() or given.startswith("~"):
            raise invalid(f"input '{given[:200]}' must be a path relative to the data directory")
        root = self.data_dir.resolve()
        if not (root / given).resolve().is_relative_to(root):
            raise invalid(f"input '{given[:200]}' is outside the data directory")
        return given

    async def create(self, body: IngestionBody) -> dict:
        name = check_id(body.name, "dataset")
        inputs = [self.inside(p) for p in body.inputs]
        if sum(i.state == "running" for i in self._by_id.values()) >= MAX_RUNNING:
            raise ApiError(render.ERROR_CODE_RATE_LIMITED,
                           f"{MAX_RUNNING} ingestions are running; try again when one has finished")
        if (self.data_dir / name).exists() or (self.data_dir / name).is_symlink() or any(
                i.name == name and i.state == "running" for i in self._by_id.values()):
            raise conflict(f"dataset '{name}' already exists")
        args = ["--out", name, "--bits", str(body.bits), "--progress-json", "--quiet"]
        if body.window:
            args += ["--window", *map(str, body.window)]
        if body.dims or body.dtype:
            args += ["--endian", body.endian, "--header-bytes", str(body.header_bytes)]
            args += ["--dims", *map(str, body.dims)] if body.dims else []
            args += ["--dtype", body.dtype] if body.dtype else []
            args += ["--spacing", *map(str, body.spacing)] if body.spacing else []
        ing = Ingestion(uuid.uuid4().hex, name, inputs)
        env = {**os.environ, "PYTHONPATH": os.pathsep.join(
            [str(SERVER_DIR), *filter(None, [os.environ.get("PYTHONPATH")])])}
        self.data_dir.mkdir(parents=True, exist_ok=True)
        ing.proc = await asyncio.create_subprocess_exec(
            sys.executable, "-m", "ingest", *args, "--", *inputs, cwd=self.data_dir, env=env,
            stdin=asyncio.subprocess.DEVNULL, stdout=asyncio.subprocess.PIPE,
            stderr=asyncio.subprocess.PIPE)
        self._by_id[ing.id] = ing
        task = asyncio.create_task(self._follow(ing))
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)
        log.info("ingestion %s: dataset '%s' from %d input(s)", ing.id, name, len(inputs))
        return ing.describe()

    def get(self, iid: str) -> dict:
        ing = self._by_id.get(iid)
        if ing is None:
            raise not_found(f"no ingestion '{iid[:64]}'")
        return ing.describe()

    def all(self) -> list[dict]:
        return [i.describe() for i in sorted(self._by_id.values(), key=lambda i: i.created)]

    async def _follow(self, ing: Ingestion) -> None:
        proc = ing.proc

        async def progress() -> None:
            async for line in proc.stdout:
                try:
                    step = json.loads(line)
                    ing.done, ing.total, ing.stage = int(step["done"]), int(step["total"]), str(step["stage"])
                except (ValueError, KeyError, TypeError):
                    pass

        _, err = await asyncio.gather(progress(), proc.stderr.read())
        rc = await proc.wait()
        ing.finished = time.time()
        if rc == 0:
            await asyncio.to_thread(self.service.datasets.refresh)
            ing.state, ing.stage = "done", "done"
            log.info("ingestion %s: dataset '%s' is ready", ing.id, ing.name)
        else:
            lines = [ln for ln in err.decode(errors="replace").splitlines() if ln.strip()]
            ing.state = "failed"
            ing.error = lines[-1].removeprefix(ERROR_PREFIX) if lines else f"exit status {rc}"
            log.info("ingestion %s failed: %s", ing.id, ing.error)

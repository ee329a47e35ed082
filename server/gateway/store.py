"""Saved flight paths, offline render jobs and views (links' long states), in SQLite (one file;
survives restarts).

Flight paths are stored in world space: {"t": seconds, "camera": {eye, center, up, fov, ...}} per
keyframe. The thesis' suites are built in, read-only, and listed beside the saved ones.
"""
from __future__ import annotations

import json
import sqlite3
import threading
import time
import uuid
from pathlib import Path

from .domain import Keyframe
from .errors import ApiError, invalid, not_found
from .protocol import render

_SCHEMA = """
CREATE TABLE IF NOT EXISTS flight_paths (
  id TEXT PRIMARY KEY,
  name TEXT NOT NULL,
  dataset TEXT,
  keyframes TEXT NOT NULL,
  created REAL NOT NULL,
  updated REAL NOT NULL
);
CREATE TABLE IF NOT EXISTS jobs (
  id TEXT PRIMARY KEY,
  spec TEXT NOT NULL,
  status TEXT NOT NULL,
  done INTEGER NOT NULL DEFAULT 0,
  total INTEGER NOT NULL,
  error TEXT,
  created REAL NOT NULL,
  finished REAL
);
CREATE TABLE IF NOT EXISTS views (
  id TEXT PRIMARY KEY,
  doc TEXT NOT NULL,
  used REAL NOT NULL
);
CREATE INDEX IF NOT EXISTS views_used ON views (used);
"""

MAX_NAME = 200
MAX_PATHS = 1000  # saved flight paths
# Views (views.py): anyone with a link may save one, so the oldest-used give way to new ones
# rather than the store refusing links once full: at most 10,000 of at most 128 KiB each.
MAX_VIEWS = 10_000
_UNFINISHED = "('queued', 'running')"  # the statuses of a job that the runner still has to do


def check_name(name) -> str:
    if not isinstance(name, str) or not name.strip() or len(name) > MAX_NAME:
        raise invalid(f"a name must be a non-empty string of at most {MAX_NAME} characters")
    try:
        name.encode("utf-8")
    except UnicodeEncodeError:  # a lone surrogate, which JSON's escapes allow: not text to keep
        raise invalid("a name must be valid Unicode text (it has a lone surrogate)")
    return name.strip()


class Store:
    def __init__(self, path: Path):
        path.parent.mkdir(parents=True, exist_ok=True)
        self._db = sqlite3.connect(str(path), check_same_thread=False, isolation_level=None)
        self._db.execute("PRAGMA journal_mode=WAL")
        self._db.executescript(_SCHEMA)
        self._lock = threading.Lock()

    def close(self) -> None:
        self._db.close()

    def _rows(self, sql: str, *args) -> list[sqlite3.Row]:
        with self._lock:
            cur = self._db.execute(sql, args)
            cur.row_factory = sqlite3.Row
            return cur.fetchall()

    # -- flight paths ----------------------------------------------------------------------------

    def create_path(self, name: str, keyframes: list[Keyframe], dataset: str | None) -> dict:
        now = time.time()
        pid = uuid.uuid4().hex
        # One statement counts and inserts, so concurrent saves cannot pass the limit together.
        self._rows("INSERT INTO flight_paths SELECT ?, ?, ?, ?, ?, ? "
                   "WHERE (SELECT COUNT(*) FROM flight_paths) < ?", pid, check_name(name),
                   dataset, json.dumps([k.model_dump() for k in keyframes]), now, now, MAX_PATHS)
        if not self._rows("SELECT 1 FROM flight_paths WHERE id = ?", pid):
            raise conflict(f"{MAX_PATHS} flight paths are saved, the most there may be: "
                           "delete one to save another")
        return self.get_path(pid)

    def list_paths(self) -> list[dict]:
        return [self._path(r, with_keyframes=False)
                for r in self._rows("SELECT * FROM flight_paths ORDER BY created")]

    def get_path(self, pid: str) -> dict:
        rows = self._rows("SELECT * FROM flight_paths WHERE id = ?", pid)
        if not rows:
            raise not_found(f"no flight path '{pid[:64]}'")
        return self._path(rows[0], with_keyframes=True)

    def rename_path(self, pid: str, name: str) -> dict:
        self.get_path(pid)
        self._rows("UPDATE flight_paths SET name = ?, updated = ? WHERE id = ?", check_name(name),
                   time.time(), pid)
        return self.get_path(pid)

    def delete_path(self, pid: str) -> None:
        self.get_path(pid)
        self._rows("DELETE FROM flight_paths WHERE id = ?", pid)

    @staticmethod
    def _path(r: sqlite3.Row, with_keyframes: bool) -> dict:
        keyframes = json.loads(r["keyframes"])
        out = {"id": r["id"], "name": r["name"], "dataset": r["dataset"], "builtin": False,
               "space": "world", "frames": len(keyframes),
               "duration": keyframes[-1]["t"] if keyframes else 0.0,
               "created": r["created"], "updated": r["updated"]}
        if with_keyframes:
            out["keyframes"] = keyframes
        return out

    # -- views -----------------------------------------------------------------------------------

    def put_view(self, vid: str, doc: str, limit: int = MAX_VIEWS) -> None:
        """Keeps a view (the same id is the same document), then lets the least recently used
        go beyond `limit`."""
        now = time.time()
        with self._lock:
            self._db.execute("INSERT INTO views VALUES (?, ?, ?) ON CONFLICT (id) DO UPDATE "
                             "SET used = excluded.used", (vid, doc, now))
            self._db.execute("DELETE FROM views WHERE id IN (SELECT id FROM views ORDER BY used "
                             "DESC LIMIT -1 OFFSET ?)", (limit,))

    def get_view(self, vid: str) -> str:
        rows = self._rows("SELECT doc FROM views WHERE id = ?", vid)
        if not rows:
            raise not_found(f"no view '{vid[:64]}' (a view not opened for long is let go)")
        self._rows("UPDATE views SET used = ? WHERE id = ?", time.time(), vid)
        return rows[0]["doc"]

    # -- jobs ------------------------------------------------------------------------------------

    def create_job(self, spec: dict, total: int, max_jobs: int, max_queued: int) -> dict:
        jid = uuid.uuid4().hex
        # One statement counts and inserts, so concurrent requests cannot pass the limits together.
        self._rows("INSERT INTO jobs (id, spec, status, total, created) "
                   "SELECT ?, ?, 'queued', ?, ? WHERE (SELECT COUNT(*) FROM jobs) < ? AND "
                   f"(SELECT COUNT(*) FROM jobs WHERE status IN {_UNFINISHED}) < ?",
                   jid, json.dumps(spec), total, time.time(), max_jobs, max_queued)
        if not self._rows("SELECT 1 FROM jobs WHERE id = ?", jid):
            if len(self.unfinished_jobs()) >= max_queued:
                raise ApiError(render.ERROR_CODE_RATE_LIMITED,
                               f"{max_queued} render jobs are queued or running, the most there "
                               "may be: try again when one has finished")
            raise conflict(f"{max_jobs} render jobs are stored, the most there may be: "
                           "delete one to start another")
        return self.get_job(jid)

    def get_job(self, jid: str) -> dict:
        rows = self._rows("SELECT * FROM jobs WHERE id = ?", jid)
        if not rows:
            raise not_found(f"no render job '{jid[:64]}'")
        return self._job(rows[0])

    def list_jobs(self) -> list[dict]:
        return [self._job(r) for r in self._rows("SELECT * FROM jobs ORDER BY created")]

    def job_statuses(self) -> dict[str, str]:
        return {r["id"]: r["status"] for r in self._rows("SELECT id, status FROM jobs")}

    def update_job(self, jid: str, **fields) -> None:
        if fields.get("status") in ("done", "failed", "cancelled"):
            fields["finished"] = time.time()
        sets = ", ".join(f"{k} = ?" for k in fields)
        self._rows(f"UPDATE jobs SET {sets} WHERE id = ?", *fields.values(), jid)

    def finish_job(self, jid: str, status: str, error: str | None = None) -> bool:
        """Marks a queued or running job done, failed or cancelled; False if it had already
        finished (a job cancelled while it failed stays cancelled) or is gone."""
        with self._lock:
            cur = self._db.execute(f"UPDATE jobs SET status = ?, error = ?, finished = ? "
                                   f"WHERE id = ? AND status IN {_UNFINISHED}",
                                   (status, error, time.time(), jid))
            return cur.rowcount == 1

    def delete_job(self, jid: str) -> None:
        self._rows("DELETE FROM jobs WHERE id = ?", jid)

    def unfinished_jobs(self) -> list[dict]:
        return [self._job(r) for r in self._rows(
            f"SELECT * FROM jobs WHERE status IN {_UNFINISHED} ORDER BY created")]

    def next_job(self) -> dict | None:
        """The oldest queued or running job: the one to render next."""
        rows = self._rows(f"SELECT * FROM jobs WHERE status IN {_UNFINISHED} ORDER BY created LIMIT 1")
        return self._job(rows[0]) if rows else None

    def jobs_finished_before(self, t: float) -> list[str]:
        return [r["id"] for r in self._rows(
            f"SELECT id FROM jobs WHERE status NOT IN {_UNFINISHED} AND finished < ?", t)]

    @staticmethod
    def _job(r: sqlite3.Row) -> dict:
        return {"id": r["id"], **json.loads(r["spec"]), "status": r["status"], "done": r["done"],
                "total": r["total"], "error": r["error"], "created": r["created"],
                "finished": r["finished"]}


def conflict(message: str) -> ApiError:
    return ApiError(render.ERROR_CODE_CONFLICT, message)

"""The mission store: one embedded SQLite database, so the mission list survives a restart.

Each mission is one row: its request (JSON), status, reason, times, metrics
(JSON) and the folder its logs went to. The instance that owns the store (it holds the
data dir's :class:`DataDirLock`) marks every mission that was ``pending``/``running`` when
the previous process died as ``aborted`` (:meth:`MissionStore.abort_running`): nothing is
flying it any more. Every write commits at once.
"""

from __future__ import annotations

import fcntl
import json
import os
import sqlite3
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

_SCHEMA = """
CREATE TABLE IF NOT EXISTS missions (
    id TEXT PRIMARY KEY,
    seq INTEGER NOT NULL,
    kind TEXT NOT NULL,
    status TEXT NOT NULL,
    reason TEXT,
    controlled_sysid INTEGER NOT NULL,
    intruder_sysids TEXT NOT NULL,
    created_unix REAL NOT NULL,
    started_unix REAL,
    ended_unix REAL,
    uplink_ms REAL NOT NULL,
    downlink_ms REAL NOT NULL,
    request TEXT NOT NULL,
    metrics TEXT NOT NULL,
    log_dir TEXT NOT NULL
)
"""
_COLUMNS = (
    "id",
    "seq",
    "kind",
    "status",
    "reason",
    "controlled_sysid",
    "intruder_sysids",
    "created_unix",
    "started_unix",
    "ended_unix",
    "uplink_ms",
    "downlink_ms",
    "request",
    "metrics",
    "log_dir",
)
_JSON_COLUMNS = ("intruder_sysids", "request", "metrics")
_UPDATABLE = frozenset({"status", "reason", "started_unix", "ended_unix", "metrics"})
ABORT_REASON = "the service stopped while the mission was running"


@dataclass(frozen=True, kw_only=True)
class MissionRecord:
    """One stored mission (``request`` and ``metrics`` are plain JSON dicts)."""

    id: str
    seq: int
    kind: str
    status: str
    reason: str | None
    controlled_sysid: int
    intruder_sysids: list[int]
    created_unix: float
    started_unix: float | None
    ended_unix: float | None
    uplink_ms: float
    downlink_ms: float
    request: dict[str, Any]
    metrics: dict[str, Any] = field(default_factory=dict)
    log_dir: str = ""


class DataDirLockedError(RuntimeError):
    """Another process holds the data dir (the message names it and that process)."""


class DataDirLock:
    """An exclusive lock on a data dir (``flock`` of ``DIR/.serve.lock``, holding our pid),
    held from before the store is opened until the process ends or :meth:`release`: one
    ``delaygcs serve`` per data dir, so a second one can neither take the first one's
    mission numbers nor mark its flying missions ``aborted``. The kernel drops the lock
    when the holder dies (also by ``kill -9``), so a stale file locks nothing.

    Raises
    ------
    DataDirLockedError
        When another process holds it.
    """

    FILE = ".serve.lock"

    def __init__(self, data_dir: Path) -> None:
        data_dir.mkdir(parents=True, exist_ok=True)
        self.path = data_dir / self.FILE
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.read(fd, 32).decode(errors="replace").strip() or "unknown"
            os.close(fd)
            raise DataDirLockedError(
                f"data dir {data_dir} is in use by another delaygcs serve (pid {holder})"
            ) from None
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        self._fd: int | None = fd

    def release(self) -> None:
        """Give the lock up (idempotent)."""
        if self._fd is not None:
            fcntl.flock(self._fd, fcntl.LOCK_UN)
            os.close(self._fd)
            self._fd = None


class MissionStore:
    """Missions in SQLite at ``path`` (created with its folder).

    Parameters
    ----------
    path : Path
        The database file; ``":memory:"`` for a throw-away store.
    abort_running : bool
        Mark the missions a previous process left ``pending``/``running`` as ``aborted``
        now (default); False: the owner calls :meth:`abort_running` once it is sure it is
        the one instance (``delaygcs serve``: after its ports are bound).
    """

    def __init__(self, path: Path | str, *, abort_running: bool = True) -> None:
        if str(path) != ":memory:":
            Path(path).parent.mkdir(parents=True, exist_ok=True)
        self.path = path
        self._lock = threading.Lock()
        self._db = sqlite3.connect(str(path), check_same_thread=False, isolation_level=None)
        self._db.execute("PRAGMA journal_mode=WAL")
        self._db.execute(_SCHEMA)
        self.aborted_on_open = self.abort_running() if abort_running else 0

    def abort_running(self) -> int:
        """Mark every ``pending``/``running`` mission ``aborted``, ended at its last logged
        step (its ``steps.jsonl``; without one, when it started or was created); how many."""
        with self._lock:
            rows = self._db.execute(
                "SELECT id, log_dir, COALESCE(started_unix, created_unix) FROM missions "
                "WHERE status IN ('pending', 'running')"
            ).fetchall()
            for mission_id, log_dir, t_start in rows:
                last = last_step_unix(Path(log_dir) / "steps.jsonl")
                self._db.execute(
                    "UPDATE missions SET status = 'aborted', reason = ?, ended_unix = ? "
                    "WHERE id = ?",
                    (ABORT_REASON, t_start if last is None else last, mission_id),
                )
            return len(rows)

    def next_seq(self) -> int:
        """1 + the highest sequence number stored (mission ids are ``m<seq>``)."""
        with self._lock:
            row = self._db.execute("SELECT COALESCE(MAX(seq), 0) FROM missions").fetchone()
        return int(row[0]) + 1

    def add(self, rec: MissionRecord) -> None:
        """Insert a new mission; ``sqlite3.IntegrityError`` if the id exists."""
        values = [getattr(rec, c) for c in _COLUMNS]
        values = [
            json.dumps(v) if c in _JSON_COLUMNS else v
            for c, v in zip(_COLUMNS, values, strict=True)
        ]
        with self._lock:
            self._db.execute(
                f"INSERT INTO missions ({', '.join(_COLUMNS)}) "
                f"VALUES ({', '.join('?' for _ in _COLUMNS)})",
                values,
            )

    def update(self, mission_id: str, **fields: Any) -> None:
        """Set some of status, reason, started_unix, ended_unix, metrics; KeyError if unknown."""
        bad = set(fields) - _UPDATABLE
        if bad:
            raise ValueError(f"cannot update {sorted(bad)}")
        if not fields:
            return
        names = sorted(fields)
        values = [json.dumps(fields[n]) if n in _JSON_COLUMNS else fields[n] for n in names]
        with self._lock:
            cur = self._db.execute(
                f"UPDATE missions SET {', '.join(f'{n} = ?' for n in names)} WHERE id = ?",
                [*values, mission_id],
            )
        if cur.rowcount == 0:
            raise KeyError(mission_id)

    def get(self, mission_id: str) -> MissionRecord | None:
        """The mission, or None."""
        with self._lock:
            row = self._db.execute(
                f"SELECT {', '.join(_COLUMNS)} FROM missions WHERE id = ?", (mission_id,)
            ).fetchone()
        return None if row is None else _record(row)

    def list(self) -> list[MissionRecord]:
        """Every mission, oldest first."""
        with self._lock:
            rows = self._db.execute(
                f"SELECT {', '.join(_COLUMNS)} FROM missions ORDER BY seq"
            ).fetchall()
        return [_record(r) for r in rows]

    def close(self) -> None:
        """Close the database (idempotent)."""
        with self._lock:
            self._db.close()


def last_step_unix(path: Path, tail_bytes: int = 1 << 20) -> float | None:
    """``t_unix`` of the last complete line of a step log (None: no file, no such line)."""
    try:
        with path.open("rb") as f:
            f.seek(max(0, f.seek(0, 2) - tail_bytes))
            lines = f.read().splitlines()
    except OSError:
        return None
    for line in reversed(lines):
        try:
            t = json.loads(line).get("t_unix")
        except (ValueError, AttributeError):
            continue  # a line cut by the crash
        if isinstance(t, int | float):
            return float(t)
    return None


def _record(row: tuple[Any, ...]) -> MissionRecord:
    d = dict(zip(_COLUMNS, row, strict=True))
    for c in _JSON_COLUMNS:
        d[c] = json.loads(d[c])
    return MissionRecord(**d)

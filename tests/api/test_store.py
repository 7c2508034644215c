"""The SQLite mission store: round trips, updates, and ``aborted`` after a restart."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from api.store import ABORT_REASON, DataDirLock, DataDirLockedError, MissionStore
from bench.bench_api import stored_mission


def test_round_trip_and_update(tmp_path: Path) -> None:
    store = MissionStore(tmp_path / "db" / "m.sqlite3")
    assert store.next_seq() == 1
    store.add(stored_mission(1, "pending"))
    assert store.get("m1") == stored_mission(1, "pending")
    store.update("m1", status="running", started_unix=1002.5, metrics={"step": 7})
    got = store.get("m1")
    assert got is not None and got.status == "running" and got.metrics == {"step": 7}
    assert got.started_unix == 1002.5
    assert store.next_seq() == 2
    assert store.get("nope") is None
    with pytest.raises(KeyError):
        store.update("nope", status="stopped")
    with pytest.raises(ValueError, match="cannot update"):
        store.update("m1", kind="tracking")
    store.close()


@pytest.mark.parametrize(
    ("status", "after_restart"),
    [
        ("pending", "aborted"),
        ("running", "aborted"),
        ("completed", "completed"),
        ("stopped", "stopped"),
        ("infeasible", "infeasible"),
        ("failed", "failed"),
        ("aborted", "aborted"),
    ],
)
def test_restart_aborts_only_flying_missions(
    tmp_path: Path, status: str, after_restart: str
) -> None:
    path = tmp_path / "m.sqlite3"
    store = MissionStore(path)
    store.add(stored_mission(1, "completed"))
    store.add(stored_mission(2, status))
    store.close()
    again = MissionStore(path)
    recs = {r.id: r for r in again.list()}
    assert [r.id for r in again.list()] == ["m1", "m2"]
    assert recs["m1"].status == "completed"
    assert recs["m2"].status == after_restart
    if status in ("pending", "running"):
        assert recs["m2"].reason == ABORT_REASON and again.aborted_on_open == 1
        assert recs["m2"].ended_unix is not None
    else:
        assert again.aborted_on_open == 0
    again.close()


def test_an_aborted_mission_ends_at_its_last_logged_step(tmp_path: Path) -> None:
    """The step log's last complete line gives ``ended_unix`` (a line cut by the crash is
    skipped); without a step log, the start."""
    logs = tmp_path / "logs"
    (logs / "m1").mkdir(parents=True)
    lines = ['{"t_unix": 1100.0, "step": 50}', '{"t_unix": 1100.1, "step": 51}', '{"t_unix": 11']
    (logs / "m1" / "steps.jsonl").write_text("\n".join(lines))
    path = tmp_path / "m.sqlite3"
    store = MissionStore(path)
    store.add(stored_mission(1, "running", started_unix=1090.0, log_dir=str(logs / "m1")))
    store.add(stored_mission(2, "running", started_unix=1095.0, log_dir=str(logs / "m2")))
    store.close()
    again = MissionStore(path)
    ended = {r.id: r.ended_unix for r in again.list()}
    assert ended == {"m1": 1100.1, "m2": 1095.0}
    again.close()


def test_the_owner_aborts_when_it_says_so(tmp_path: Path) -> None:
    """``abort_running=False``: opening leaves the flying missions alone (a second instance
    must not touch them); the owner calls :meth:`MissionStore.abort_running` itself."""
    path = tmp_path / "m.sqlite3"
    store = MissionStore(path)
    store.add(stored_mission(1, "running"))
    store.close()
    again = MissionStore(path, abort_running=False)
    assert again.aborted_on_open == 0 and again.list()[0].status == "running"
    assert again.abort_running() == 1
    assert again.list()[0].status == "aborted"
    again.close()


def test_the_data_dir_lock_admits_one_holder(tmp_path: Path) -> None:
    lock = DataDirLock(tmp_path)
    with pytest.raises(DataDirLockedError, match=rf"pid {os.getpid()}"):
        DataDirLock(tmp_path)
    lock.release()
    DataDirLock(tmp_path).release()  # free again

"""Benchmark: the HTTP API on a real uvicorn server (127.0.0.1), and the per-step event encoding.

Rows (wall time per request from a keep-alive httpx client, median and p99 of
``n`` requests; the machine is shared, so read them as orders of magnitude):

- ``GET /health``, ``GET /vehicles``, ``GET /link``: the cheap reads;
- ``GET /missions`` with ``n_missions`` stored missions (SQLite + pydantic);
- ``snapshot encode``: one step record (horizon 9) -> ``/predictions`` body
  -> JSON, which the event stream does once per control step and subscriber
  (no HTTP). At dt = 0.1 s it must stay far below 100 ms.

Run with ``python -m bench.bench_api``.
"""

from __future__ import annotations

import dataclasses
import tempfile
import time
from pathlib import Path
from typing import Any

import httpx
import numpy as np

from api.service import snapshot_public
from api.store import MissionRecord, MissionStore
from bench.stack import start_server


def _stats(samples_s: list[float]) -> dict[str, float]:
    a = 1e3 * np.asarray(samples_s)
    return {"median_ms": float(np.median(a)), "p99_ms": float(np.percentile(a, 99))}


def _measured(sysid: int, pos_ned_m: list[float], vel_ned_m_s: list[float]) -> dict[str, Any]:
    """A measurement of :func:`step_record`'s, two steps (0.2 s) older than its step 60."""
    return {
        "sysid": sysid,
        "pos_ned_m": pos_ned_m,
        "vel_ned_m_s": vel_ned_m_s,
        "t_unix": 999.8,
        "age_s": 0.2,
        "meas_step": 58,
    }


def step_record(rng: np.random.Generator, n: int = 9, *, with_plan: bool = False) -> dict[str, Any]:
    """A step-log record (:mod:`gcs.live.records`) of vehicle 1 avoiding vehicle 2.

    Parameters
    ----------
    rng : numpy.random.Generator
        Draws the predicted sets' shapes (positive definite, m^2) and the half-spaces'
        unit normals.
    n : int
        Horizon, steps: one predicted set and one half-space per plan index 1..n.
    with_plan : bool
        Add the MPC plan, ``n + 1`` positions (row 0: the effect instant).

    Returns
    -------
    dict
        The record as the step log's JSON line holds it, with every part
        :func:`api.service.snapshot_public` reads.
    """
    normals = rng.normal(size=(n, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    shapes = [(m @ m.T + np.eye(3)).tolist() for m in rng.normal(size=(n, 3, 3))]
    rec: dict[str, Any] = {
        "t_unix": 1000.0,
        "step": 60,
        "own": _measured(1, [0.0, 0.0, -10.0], [1.0, 0.0, 0.0]),
        "intruders": [_measured(2, [3.0, 4.0, -10.0], [0.0, 5.0, 0.0])],
        "predicted_sets": [
            {
                "sysid": 2,
                "t_unix": 1000.1 + 0.1 * j,
                "target_step": 62 + j,
                "plan_index": j + 1,
                "center_ned_m": [float(j), 0.0, -10.0],
                "shape_m2": shapes[j],
            }
            for j in range(n)
        ],
        "own_predicted": {"pos_ned_m": [0.1, 0.0, -10.0]},
        "halfspaces": [{"normals": normals.tolist(), "offsets": list(range(n))}],
        "command": {"pos_ned_m": [0.2, 0.0, -10.0]},
        "solver": {"status": "SOLVED", "solve_time_ms": 0.5},
        "delays": {"uplink_steps": 1},
    }
    if with_plan:
        rec["plan"] = {"pos_ned_m": [[0.1 * i, 0.0, -10.0] for i in range(n + 1)]}
    return rec


def stored_mission(seq: int, status: str, **fields: Any) -> MissionRecord:
    """Mission ``m{seq}`` as :class:`api.store.MissionStore` keeps it: vehicle 1 avoiding
    vehicle 2, created at Unix ``1000 + seq`` s, delays 100 ms up and 200 ms down, its log
    in ``/logs/m{seq}``; ``fields`` replace any of these."""
    record = MissionRecord(
        id=f"m{seq}",
        seq=seq,
        kind="avoidance",
        status=status,
        reason=None,
        controlled_sysid=1,
        intruder_sysids=[2],
        created_unix=1000.0 + seq,
        started_unix=None,
        ended_unix=None,
        uplink_ms=100.0,
        downlink_ms=200.0,
        request={"kind": "avoidance", "controlled_sysid": 1, "intruder_sysids": [2]},
        metrics={"step": seq},
        log_dir=f"/logs/m{seq}",
    )
    return dataclasses.replace(record, **fields)


def rows_api(n: int = 300, n_missions: int = 200) -> list[dict[str, Any]]:
    """Request latencies and the snapshot encoding time (see the module docstring)."""
    tmp = Path(tempfile.mkdtemp(prefix="bench-api-"))
    store = MissionStore(tmp / "missions.sqlite3")
    for i in range(1, n_missions + 1):
        store.add(
            stored_mission(
                i,
                "completed",
                reason="done",
                created_unix=1e9 + i,
                metrics={"step": 250},
                log_dir=str(tmp / f"m{i}"),
            )
        )
    store.close()
    server = start_server(tmp)
    rows: list[dict[str, Any]] = []
    try:
        with httpx.Client(base_url=server.url) as c:
            for path in ("/health", "/vehicles", "/link", "/missions"):
                samples = []
                for _ in range(n if path != "/missions" else max(n // 10, 10)):
                    t0 = time.perf_counter()
                    c.get(path).raise_for_status()
                    samples.append(time.perf_counter() - t0)
                label = f"GET {path}" + (f" ({n_missions} stored)" if path == "/missions" else "")
                rows.append({"what": label, "n": len(samples), **_stats(samples)})
    finally:
        server.stop(10.0)
    rec = step_record(np.random.default_rng(0))
    samples = []
    for _ in range(n):
        t0 = time.perf_counter()
        snapshot_public("m1", "running", rec, (0.0, 0.0, -10.0)).model_dump_json()
        samples.append(time.perf_counter() - t0)
    rows.append({"what": "snapshot encode (horizon 9)", "n": n, **_stats(samples)})
    return rows


if __name__ == "__main__":
    from gcs.console import emit_table

    emit_table(rows_api(), title="bench api")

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

import socket
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import uvicorn

from api.main import create_app
from api.service import snapshot_public
from api.settings import Settings
from api.store import MissionRecord, MissionStore


def _stats(samples_s: list[float]) -> dict[str, float]:
    a = 1e3 * np.asarray(samples_s)
    return {"median_ms": float(np.median(a)), "p99_ms": float(np.percentile(a, 99))}


def _record(rng: np.random.Generator, n: int = 9) -> dict[str, Any]:
    m = rng.normal(size=(n, 3, 3))
    normals = rng.normal(size=(n, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    meas = {
        "sysid": 2,
        "pos_ned_m": [1.0, 2.0, -10.0],
        "vel_ned_m_s": [0.0, 1.0, 0.0],
        "t_unix": 1.0,
        "age_s": 0.2,
        "meas_step": 10,
    }
    return {
        "t_unix": 2.0,
        "step": 12,
        "own": {**meas, "sysid": 1},
        "intruders": [meas],
        "predicted_sets": [
            {
                "sysid": 2,
                "t_unix": 2.0 + j,
                "target_step": 13 + j,
                "plan_index": j + 1,
                "center_ned_m": [float(j), 0.0, -10.0],
                "shape_m2": (m[j] @ m[j].T).tolist(),
            }
            for j in range(n)
        ],
        "halfspaces": [{"normals": normals.tolist(), "offsets": list(range(n))}],
        "solver": {"status": "SOLVED", "solve_time_ms": 0.5},
    }


def rows_api(n: int = 300, n_missions: int = 200) -> list[dict[str, Any]]:
    """Request latencies and the snapshot encoding time (see the module docstring)."""
    tmp = Path(tempfile.mkdtemp(prefix="bench-api-"))
    store = MissionStore(tmp / "missions.sqlite3")
    req = {"kind": "avoidance", "controlled_sysid": 1, "intruder_sysids": [2]}
    for i in range(1, n_missions + 1):
        store.add(
            MissionRecord(
                id=f"m{i}",
                seq=i,
                kind="avoidance",
                status="completed",
                reason="done",
                controlled_sysid=1,
                intruder_sysids=[2],
                created_unix=1e9 + i,
                started_unix=None,
                ended_unix=None,
                uplink_ms=100.0,
                downlink_ms=200.0,
                request=req,
                metrics={"step": 250},
                log_dir=str(tmp / f"m{i}"),
            )
        )
    store.close()
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = int(s.getsockname()[1])
    cfg = Settings(listen="udpin:127.0.0.1:0", host="127.0.0.1", port=port, data_dir=tmp)
    server = uvicorn.Server(
        uvicorn.Config(create_app(cfg), host="127.0.0.1", port=port, log_level="warning")
    )
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    while not server.started:
        time.sleep(0.01)
    rows: list[dict[str, Any]] = []
    try:
        with httpx.Client(base_url=f"http://127.0.0.1:{port}") as c:
            for path in ("/health", "/vehicles", "/link", "/missions"):
                samples = []
                for _ in range(n if path != "/missions" else max(n // 10, 10)):
                    t0 = time.perf_counter()
                    c.get(path).raise_for_status()
                    samples.append(time.perf_counter() - t0)
                label = f"GET {path}" + (f" ({n_missions} stored)" if path == "/missions" else "")
                rows.append({"what": label, "n": len(samples), **_stats(samples)})
    finally:
        server.should_exit = True
        thread.join(10)
    rec = _record(np.random.default_rng(0))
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

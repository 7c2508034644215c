"""Benchmark: the control loop's timing while many HTTP clients read a running mission.

A real stack on 127.0.0.1 (``delaygcs sim`` with two vehicles and ``delaygcs serve``,
each its own process) flies a tracking mission behind a hovering intruder (a steady
loop that neither ends nor turns infeasible during the windows). For an idle window
and then a loaded window (``pollers`` clients each polling ``GET /missions/{id}/predictions`` every
``period_s``, plus ``streams`` clients on ``GET /missions/{id}/events``) it measures,
per control step:

* the *cycle latency*: the time from the step's grid instant ``t_origin + k dt`` (the
  step log's ``t_unix``) to the moment its SET_POSITION_TARGET_LOCAL_NED left the GCS
  (the .tlog stamps every outgoing datagram with the send time) -- wake-up lateness
  plus the step's work;
* a *deadline miss*: a step skipped by the loop (a gap in the step numbers: the loop
  overran by more than dt) or whose setpoint left later than ``dt`` after its instant.

Rows: idle and loaded p50/p99 cycle latency, miss rate, request counts and request
latency, and the server process's CPU (idle and loaded, %, and the extra CPU per
request or streamed event, ms: unlike the latencies, not changed by other load on the
machine). Run with ``python -m bench.bench_api_load [--pollers 50 --streams 10]``.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import socket
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx
import numpy as np

from bench import stack


@dataclass(frozen=True, kw_only=True)
class StepTiming:
    """Per-step timing of a mission, from its step log and .tlog.

    Attributes
    ----------
    t_grid_s : ndarray, shape (n,)
        Grid instant of each logged step, Unix s.
    latency_s : ndarray, shape (n,)
        Send time of the step's setpoint minus its grid instant, s (NaN: none sent
        within dt).
    skipped_grid_s : ndarray, shape (m,)
        Grid instants of steps the loop skipped, Unix s.
    dt_s : float
        Control period, s.
    """

    t_grid_s: np.ndarray
    latency_s: np.ndarray
    skipped_grid_s: np.ndarray
    dt_s: float

    def window(self, t0_s: float, t1_s: float) -> dict[str, float]:
        """p50/p99 cycle latency (ms) and deadline-miss rate of the steps in [t0, t1)."""
        sel = (self.t_grid_s >= t0_s) & (self.t_grid_s < t1_s)
        lat = self.latency_s[sel]
        skipped = int(np.sum((self.skipped_grid_s >= t0_s) & (self.skipped_grid_s < t1_s)))
        late = int(np.sum(~np.isfinite(lat) | (lat > self.dt_s)))
        ok = lat[np.isfinite(lat)]
        n = int(sel.sum()) + skipped
        return {
            "steps": float(n),
            "p50_ms": float(1e3 * np.median(ok)) if ok.size else float("nan"),
            "p99_ms": float(1e3 * np.percentile(ok, 99)) if ok.size else float("nan"),
            "max_ms": float(1e3 * ok.max()) if ok.size else float("nan"),
            "misses": float(skipped + late),
            "miss_rate": (skipped + late) / n if n else float("nan"),
        }


def step_timing(
    steps_path: Path, tlog_path: Path, dt_s: float = 0.1, gcs_sysid: int = 255
) -> StepTiming:
    """Join the step log's grid instants with the setpoint send times of the .tlog."""
    from pymavlink import mavutil

    recs = []
    with open(steps_path, encoding="utf-8") as fh:
        for line in fh:
            if line.endswith("\n"):
                recs.append(json.loads(line))
    steps = np.array([r["step"] for r in recs], dtype=int)
    t_grid = np.array([r["t_unix"] for r in recs], dtype=float)
    mlog = mavutil.mavlink_connection(str(tlog_path))
    sent: list[float] = []
    while (msg := mlog.recv_match(type="SET_POSITION_TARGET_LOCAL_NED")) is not None:
        if msg.get_srcSystem() == gcs_sysid:
            sent.append(float(msg._timestamp))
    mlog.close()
    t_sent = np.sort(np.asarray(sent))
    i = np.searchsorted(t_sent, t_grid - 1e-3)
    nxt = np.where(i < t_sent.size, t_sent[np.minimum(i, t_sent.size - 1)], np.inf)
    lat = nxt - t_grid
    lat[lat > dt_s] = np.nan
    skipped: list[float] = []
    for a, b, ta in zip(steps[:-1], steps[1:], t_grid[:-1], strict=True):
        skipped += [float(ta + (j - a) * dt_s) for j in range(a + 1, b)]
    return StepTiming(t_grid_s=t_grid, latency_s=lat, skipped_grid_s=np.asarray(skipped), dt_s=dt_s)


async def run_load(
    url: str, mission_id: str, *, pollers: int, streams: int, period_s: float, duration_s: float
) -> dict[str, float]:
    """``pollers`` clients GET /predictions every ``period_s`` and ``streams`` clients read
    the event stream, for ``duration_s``; counts and request latency (ms)."""
    lat: list[float] = []
    errors = 0
    events = 0
    t_end = time.monotonic() + duration_s
    limits = httpx.Limits(max_connections=pollers + streams + 4)

    async with httpx.AsyncClient(base_url=url, timeout=10.0, limits=limits) as client:

        async def poll() -> None:
            nonlocal errors
            nxt = time.monotonic()
            while (now := time.monotonic()) < t_end:
                t0 = now
                try:
                    r = await client.get(f"/missions/{mission_id}/predictions")
                    if r.status_code != 200:
                        errors += 1
                except httpx.HTTPError:
                    errors += 1
                lat.append(time.monotonic() - t0)
                nxt += period_s
                await asyncio.sleep(max(0.0, nxt - time.monotonic()))

        async def stream() -> None:
            nonlocal events, errors
            try:
                async with client.stream("GET", f"/missions/{mission_id}/events") as r:
                    async for line in r.aiter_lines():
                        if line.startswith("data:"):
                            events += 1
                        if time.monotonic() >= t_end:
                            return
            except httpx.HTTPError:
                errors += 1

        tasks = [asyncio.create_task(poll()) for _ in range(pollers)]
        tasks += [asyncio.create_task(stream()) for _ in range(streams)]
        await asyncio.wait(tasks, timeout=duration_s + 15.0)
        for t in tasks:
            t.cancel()
    a = 1e3 * np.asarray(lat) if lat else np.array([np.nan])
    return {
        "requests": float(len(lat)),
        "errors": float(errors),
        "events": float(events),
        "req_p50_ms": float(np.median(a)),
        "req_p99_ms": float(np.percentile(a, 99)),
    }


def _cpu_s(pid: int) -> float:
    """User + system CPU time of a process so far, s (Linux ``/proc/PID/stat``)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def start_tracking(c: httpx.Client, duration_s: float, timeout_s: float) -> str:
    """Start vehicle 1 tracking vehicle 2 for ``duration_s`` (``POST /missions``) once a GCS
    heartbeat is through, and wait up to ``timeout_s`` for its first 10 steps; its id.

    Raises
    ------
    RuntimeError
        When the mission is refused, or does not reach 10 steps in time.
    """
    time.sleep(2.0)  # a GCS heartbeat through before arming
    r = stack.post_mission(c, "tracking", duration_s=duration_s)
    if r.status_code != 201:
        raise RuntimeError(f"mission refused: {r.status_code} {r.text}")
    mid = str(r.json()["id"])
    stack.wait_until(
        lambda: c.get(f"/missions/{mid}").json()["metrics"]["step"] >= 10,
        timeout_s,
        "the mission to run",
    )
    return mid


def measure(
    *, pollers: int, streams: int, period_s: float, idle_s: float, load_s: float
) -> dict[str, Any]:
    """Fly one tracking mission on a fresh stack: idle window, then loaded window."""
    data = Path(tempfile.mkdtemp(prefix="bench-api-load-"))
    udp, http = stack.free_port(socket.SOCK_DGRAM), stack.free_port(socket.SOCK_STREAM)
    url = f"http://127.0.0.1:{http}"
    # the intruder hovers: a steady mission
    sim_args = stack.two_vehicle_sim_args(udp, "--param", "SIM_INTR_DELAY_S=3600")
    with (
        stack.running(sim_args, "sim: ready"),
        stack.running(stack.serve_args(udp, http, data), "serve: ready") as serve,
        httpx.Client(base_url=url, timeout=30.0) as c,
    ):
        stack.wait_until(lambda: stack.vehicles_heard(c), 20, "both vehicles")
        # the loaded window must end before the mission
        mid = start_tracking(c, idle_s + load_s + 20.0, timeout_s=60)
        t_idle0, cpu_idle0 = time.time(), _cpu_s(serve.pid)
        time.sleep(idle_s)
        t_load0, cpu_load0 = time.time(), _cpu_s(serve.pid)
        load = asyncio.run(
            run_load(
                url, mid, pollers=pollers, streams=streams, period_s=period_s, duration_s=load_s
            )
        )
        t_load1, cpu_load1 = time.time(), _cpu_s(serve.pid)
        # the server's own CPU: a per-request cost that other load on the machine
        # does not change (the latencies above it does)
        load["serve_cpu_idle_pct"] = 100 * (cpu_load0 - cpu_idle0) / (t_load0 - t_idle0)
        load["serve_cpu_load_pct"] = 100 * (cpu_load1 - cpu_load0) / (t_load1 - t_load0)
        load["serve_cpu_ms_per_req"] = (
            1e3
            * (
                (cpu_load1 - cpu_load0)
                - (cpu_load0 - cpu_idle0) * (t_load1 - t_load0) / (t_load0 - t_idle0)
            )
            / max(1.0, load["requests"] + load["events"])
        )
        status = c.get(f"/missions/{mid}").json()["status"]
        c.post(f"/missions/{mid}/stop", json={})
        time.sleep(0.5)
    mdir = data / "missions" / mid
    timing = step_timing(mdir / "steps.jsonl", mdir / "mission.tlog")
    idle = timing.window(t_idle0, t_load0)
    loaded = timing.window(t_load0 + 0.5, t_load1)
    return {
        "idle": idle,
        "loaded": loaded,
        "load": load,
        "status_under_load": status,
        "p99_ratio": loaded["p99_ms"] / idle["p99_ms"],
    }


WINDOW_S = 50.0
"""Length of the idle and the loaded window, s: about 500 control steps each, so the
p99 rests on five samples above it, not on the second-largest of 150."""


def rows_api_load(pollers: int = 50, streams: int = 10) -> list[dict[str, Any]]:
    """The idle and loaded rows (for ``delaygcs bench``'s table)."""
    res = measure(pollers=pollers, streams=streams, period_s=0.1, idle_s=WINDOW_S, load_s=WINDOW_S)
    return [
        {
            "window": w,
            "pollers": pollers if w == "loaded" else 0,
            "streams": streams if w == "loaded" else 0,
            **res[w],
            **(
                {"req_p99_ms": res["load"]["req_p99_ms"], "p99_ratio": res["p99_ratio"]}
                if w == "loaded"
                else {}
            ),
        }
        for w in ("idle", "loaded")
    ]


def main(argv: list[str] | None = None) -> int:
    """Print the idle and loaded rows."""
    from gcs.console import emit_json, emit_table

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--pollers", type=int, default=50)
    ap.add_argument("--streams", type=int, default=10)
    ap.add_argument("--period-s", type=float, default=0.1)
    ap.add_argument("--idle-s", type=float, default=WINDOW_S)
    ap.add_argument("--load-s", type=float, default=WINDOW_S)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    res = measure(
        pollers=a.pollers, streams=a.streams, period_s=a.period_s, idle_s=a.idle_s, load_s=a.load_s
    )
    if a.json:
        emit_json(res)
        return 0
    rows = [
        {"window": w, **{k: round(v, 3) for k, v in res[w].items()}} for w in ("idle", "loaded")
    ]
    emit_table(rows)
    emit_json({"load": res["load"], "p99_ratio": res["p99_ratio"]})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Benchmark: a flying mission while hundreds of strangers send to the GCS's MAVLink port.

Issue 17's finding: with a ground-peer table anyone could join, 430 senders of one GCS
HEARTBEAT each (214 datagrams/s in) got every vehicle datagram re-sent to them, and the
control loop shared with that re-sending went from ~300 to 484 steps, measurement age
p50 0.22 -> 0.77 s. Here a real stack on 127.0.0.1 (``delaygcs sim`` with two vehicles,
``delaygcs serve`` as it starts by default: no ``--forward``) flies one tracking mission
behind a hovering intruder; an idle window, then a window in which ``strangers`` UDP
sockets each send a GCS HEARTBEAT (a distinct sysid, 21 bytes) every ``period_s``.

Per window: logged steps against the grid's (window / dt), deadline misses (skipped steps,
late setpoints: :func:`bench.bench_api_load.step_timing`), measurement age p50 of the own
vehicle and of the intruder (the step log's ``age_s``), the mission tlog's growth, and in
the loaded window the datagrams that came back to the strangers (0: nobody is a reflector
for them). Issue 17's acceptance: steps within 2 % and age p50 within 20 ms of the idle
window. Run with ``delaygcs bench strangers`` or ``python -m bench.bench_strangers``.
"""

from __future__ import annotations

import argparse
import json
import socket
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import httpx
import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from bench import stack
from bench.bench_api_load import start_tracking, step_timing

STRANGERS = 430
PERIOD_S = 2.0
WINDOW_S = 30.0
"""Length of the idle and the loaded window, s (about 300 control steps each)."""
DT_S = 0.1


class Strangers(threading.Thread):
    """``n`` UDP sockets on 127.0.0.1, each sending a GCS HEARTBEAT to ``target`` every
    ``period_s`` (spread evenly), until :attr:`stop` is set; counts what comes back."""

    def __init__(self, n: int, target: tuple[str, int], period_s: float) -> None:
        super().__init__(name="strangers", daemon=True)
        self.target, self.period_s = target, period_s
        self.socks = []
        self.beats = []
        for i in range(n):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.bind((stack.LOCALHOST, 0))
            s.setblocking(False)
            self.socks.append(s)
            mav = mavlink2.MAVLink(None, srcSystem=1 + i % 250, srcComponent=190)
            msg = mavlink2.MAVLink_heartbeat_message(
                mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3
            )
            self.beats.append(bytes(msg.pack(mav)))
        self.stop = threading.Event()
        self.sent = 0
        self.received = 0

    def run(self) -> None:
        gap_s = self.period_s / len(self.socks)
        t_next = time.monotonic()
        i = 0
        while not self.stop.is_set():
            self.socks[i].sendto(self.beats[i], self.target)
            self.sent += 1
            i = (i + 1) % len(self.socks)
            if i == 0:
                self._drain()
            t_next += gap_s
            delay = t_next - time.monotonic()
            if delay > 0:
                time.sleep(delay)
        self._drain()

    def _drain(self) -> None:
        for s in self.socks:
            while True:
                try:
                    s.recv(65536)
                except BlockingIOError:
                    break
                self.received += 1

    def close(self) -> None:
        for s in self.socks:
            s.close()


def _window(recs: list[dict[str, Any]], t0: float, t1: float, misses: float) -> dict[str, float]:
    sel = [r for r in recs if t0 <= r["t_unix"] < t1]
    own = [r["own"]["age_s"] for r in sel]
    intr = [i["age_s"] for r in sel for i in r["intruders"]]
    return {
        "steps": float(len(sel)),
        "grid_steps": (t1 - t0) / DT_S,
        "misses": misses,
        "own_age_p50_ms": 1e3 * float(np.median(own)) if own else float("nan"),
        "intruder_age_p50_ms": 1e3 * float(np.median(intr)) if intr else float("nan"),
    }


def measure(strangers: int, period_s: float, window_s: float) -> dict[str, Any]:
    """One tracking mission on a fresh stack: an idle window, then the strangers' window."""
    data = Path(tempfile.mkdtemp(prefix="bench-strangers-"))
    udp, http = stack.free_port(socket.SOCK_DGRAM), stack.free_port(socket.SOCK_STREAM)
    sim_args = stack.two_vehicle_sim_args(udp, "--param", "SIM_INTR_DELAY_S=3600")
    crowd = Strangers(strangers, (stack.LOCALHOST, udp), period_s)
    with (
        stack.running(sim_args, "sim: ready"),
        stack.running(stack.serve_args(udp, http, data), "serve: ready"),
        httpx.Client(base_url=f"http://127.0.0.1:{http}", timeout=30.0) as c,
    ):
        stack.wait_until(lambda: stack.vehicles_heard(c), 20, "both vehicles")
        mid = start_tracking(c, 2 * window_s + 20.0, timeout_s=60)
        tlog = data / "missions" / mid / "mission.tlog"
        t0, size0 = time.time(), tlog.stat().st_size
        time.sleep(window_s)
        t1, size1 = time.time(), tlog.stat().st_size
        crowd.start()
        time.sleep(window_s)
        crowd.stop.set()
        crowd.join(10.0)
        t2, size2 = time.time(), tlog.stat().st_size
        status = c.get(f"/missions/{mid}").json()["status"]
        c.post(f"/missions/{mid}/stop", json={})
        time.sleep(0.5)
    crowd.close()
    mdir = data / "missions" / mid
    with open(mdir / "steps.jsonl", encoding="utf-8") as fh:
        recs = [json.loads(line) for line in fh if line.endswith("\n")]
    timing = step_timing(mdir / "steps.jsonl", tlog, dt_s=DT_S)
    idle = _window(recs, t0, t1, timing.window(t0, t1)["misses"])
    loaded = _window(recs, t1 + 0.5, t2, timing.window(t1 + 0.5, t2)["misses"])
    idle["tlog_kb_s"] = (size1 - size0) / 1e3 / (t1 - t0)
    loaded["tlog_kb_s"] = (size2 - size1) / 1e3 / (t2 - t1)
    loaded["datagrams_in_s"] = crowd.sent / (t2 - t1)
    loaded["datagrams_back"] = float(crowd.received)
    return {"idle": idle, "loaded": loaded, "status_under_load": status}


def rows_strangers(
    strangers: int = STRANGERS, period_s: float = PERIOD_S, window_s: float = WINDOW_S
) -> list[dict[str, Any]]:
    """The idle and loaded rows, the loaded one with its changes against the idle one."""
    res = measure(strangers, period_s, window_s)
    idle, loaded = res["idle"], res["loaded"]
    rate = [w["steps"] / w["grid_steps"] for w in (idle, loaded)]
    loaded["step_rate_change_pct"] = 100.0 * (rate[1] / rate[0] - 1.0)
    loaded["own_age_change_ms"] = loaded["own_age_p50_ms"] - idle["own_age_p50_ms"]
    loaded["intruder_age_change_ms"] = loaded["intruder_age_p50_ms"] - idle["intruder_age_p50_ms"]
    return [
        {"window": "idle", "strangers": 0, **idle},
        {"window": "strangers", "strangers": strangers, **loaded},
    ]


def main(argv: list[str] | None = None) -> int:
    """Print the two rows."""
    from gcs.console import emit_json, emit_table

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--strangers", type=int, default=STRANGERS)
    ap.add_argument("--period-s", type=float, default=PERIOD_S)
    ap.add_argument("--window-s", type=float, default=WINDOW_S)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    rows = rows_strangers(a.strangers, a.period_s, a.window_s)
    if a.json:
        emit_json({"rows": rows})
    else:
        emit_table(rows, title="bench strangers")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

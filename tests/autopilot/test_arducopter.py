"""Issue 16 on a real autopilot: ``delaygcs run avoidance`` flying ArduCopter SITL (sysid 1)
past our simulated intruder (sysid 2), directly, through ``delaygcs proxy``, and through
the HTTP API (``delaygcs serve``).

The truth of the ArduCopter is SITL's SIM_STATE (:mod:`tests.helpers.ardupilot`), placed in
the frame the step log says it is in (its ``frame``: the controlled vehicle's own local
frame) or, in step logs that do not say, about SITL's GPS_GLOBAL_ORIGIN: the frame of the
LOCAL_POSITION_NED the GCS flies on either way. The intruder's truth is ``delaygcs sim
--truth``, in its own local frame about its origin (its ``--home``, SITL's home),
converted to the same frame (:func:`gcs.geo.change_origin`).
The intruder starts where the thesis puts it (``gcs.thesis.INTRUDER_START_NED_M``) and
hovers :data:`INTRUDER_DELAY_S` before it flies its path, so that it has flown about the
thesis' head start when the mission starts.

Each test prints a table of what it measured (``pytest -s``) and checks issue 16's
acceptance as it is written (points 2 and 3):

* measured downlink and uplink within 30 ms of what is injected plus the link's own
  delay (half the TIMESYNC round trip of SITL's SERIAL1 on the same loopback);
* own-measurement error (the GCS's claim of where its vehicle was, ``own.pos_ned_m`` at
  ``own.meas_step_t_unix`` in ``steps.jsonl``, against SIM_STATE) below 0.5 m;
* horizontal speed never above the plan's cap by more than 10 % (the cap: 3 m/s per axis,
  so sqrt(2) 3 m/s horizontally);
* goal reached without oscillation: within the goal tolerance for 2 s, at most 5 s after
  first entering it, and never farther from the goal after that first entry than 3 goal
  tolerances (1.5 m; the velocity lead's, :func:`gcs.live.guided.velocity_lead_steps`);
* true closest pass >= the safety radius.

All checks are evaluated and the failed ones are listed together. The vehicle flies the
plan because the GCS sets ArduCopter's own guided-mode limits to the plan's and sends
velocity setpoints, led by its jerk ramp (:mod:`gcs.live.guided`); the summary's ``tracking``
(:mod:`gcs.live.tracking`) is printed beside the truth's figures.
"""

from __future__ import annotations

import dataclasses
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest

from api.schemas import ACTIVE_STATES
from bench.stack import (
    LOCALHOST,
    free_port,
    post_mission,
    serve_args,
    vehicles_heard,
    wait_until,
)
from gcs import thesis
from gcs.geo import Home, change_origin
from gcs.live.config import RunnerConfig
from gcs.steplog import read_jsonl
from tests.conftest import DelaygcsProcess, SimProcess, _start_delaygcs
from tests.helpers.ardupilot import (
    SITL_HOME,
    ArduCopterSitl,
    TruthTrack,
    diagonal_cap_m_s,
    home_arg,
    horizontal_speed_m_s,
)
from tests.helpers.runs import cli_options, local_addr, proxy_stats, run_args, summary_of

pytestmark = [pytest.mark.integration, pytest.mark.slow, pytest.mark.serial, pytest.mark.autopilot]

RUNNER = RunnerConfig()
MISSION = RUNNER.mission
GOAL_NED_M = np.array(MISSION.goal_ned_m)
CAP_PER_AXIS_M_S = MISSION.mpc_config().max_speed_m_s
CAP_HORIZONTAL_M_S = diagonal_cap_m_s(CAP_PER_AXIS_M_S)

# issue 16's acceptance
DELAY_TOLERANCE_MS = 30.0
OWN_ERROR_MAX_M = 0.5
SPEED_OVER_CAP = 0.10
SETTLE_HOLD_S = 2.0
SETTLE_WITHIN_S = 5.0
# the velocity lead's (gcs.live.guided.velocity_lead_steps): without it the vehicle stopped
# 3.6 m past the goal
GOAL_OVERSHOOT_MAX_M = 3.0 * MISSION.goal_tolerance_m

SITL_SETUP_S = 20.0
"""About how long ``delaygcs run`` takes to bring SITL to the mission's start (GUIDED, arm,
take-off to 10 m at 2.5 m/s where it stands, then 8.2 m to the thesis start at 1.5 m/s and
settle: ``goto_start``, on for the thesis geometry)."""
INTRUDER_DELAY_S = SITL_SETUP_S - thesis.INTRUDER_HEAD_START_S
"""``SIM_INTR_DELAY_S``: the intruder hovers at its start this long, so it has flown about
the thesis' head start when the mission starts."""
RUN_TIMEOUT_S = 150.0
"""``delaygcs run --timeout-s`` (setup included)."""
TRUTH_AFTER_S = 8.0
"""Truth kept after the GCS ended: the settling window may run past the mission's end
(the GCS ends at the first step within the goal tolerance and leaves the vehicle holding)."""


@dataclass(frozen=True, kw_only=True)
class Flight:
    """What one mission left: the GCS's summary and steps, both truths, the link's delay."""

    summary: dict[str, Any]
    steps: list[dict[str, Any]]
    truth: TruthTrack
    intruder_t_unix: np.ndarray
    """Intruder truth times, Unix s, shape (m,)."""
    intruder_pos_ned_m: np.ndarray
    """Intruder truth in the ArduCopter's local frame, shape (m, 3)."""
    intruder_vel_ned_m_s: np.ndarray
    link_own_ms: float | None
    sitl: str
    """:meth:`ArduCopterSitl.describe`."""
    ekf_origin: Home
    """SITL's GPS_GLOBAL_ORIGIN (the truth is in :attr:`truth`'s origin, the mission frame)."""
    injected_uplink_ms: float
    injected_downlink_ms: float
    gcs_output: list[str]


@dataclass(frozen=True)
class Check:
    name: str
    measured: str
    limit: str
    ok: bool


def fly(
    sitl: ArduCopterSitl,
    gcs_port: int,
    out_dir: Path,
    delaygcs: Callable[..., DelaygcsProcess],
    start_sim: Callable[..., SimProcess],
    *,
    uplink_ms: float,
    downlink_ms: float,
    floors_ms: tuple[float, float] = (RUNNER.uplink_ms, RUNNER.downlink_ms),
    more_listen: tuple[str, ...] = (),
) -> Flight:
    """``delaygcs run avoidance`` listening on udp 127.0.0.1:``gcs_port`` (where the intruder
    sends) and ``more_listen``, and the intruder, to the mission's end.

    ``uplink_ms``/``downlink_ms``: what is injected on the controlled vehicle's link;
    ``floors_ms``: the GCS's ``--uplink-ms``/``--downlink-ms`` (default: its defaults).
    """
    log_dir = out_dir / "log"
    listen = [a for address in more_listen for a in ("--listen", address)]
    run = delaygcs(
        *run_args(
            "avoidance",
            gcs_port,
            uplink_ms=floors_ms[0],
            downlink_ms=floors_ms[1],
            log_dir=log_dir,
            timeout_s=RUN_TIMEOUT_S,
            extra=(*listen, "--json"),
        )
    )
    intruder = start_intruder(start_sim, gcs_port, out_dir)
    summary = summary_of(run, RUN_TIMEOUT_S + 30.0)
    return collect(
        sitl,
        summary,
        log_dir / "steps.jsonl",
        intruder,
        out_dir,
        injected_ms=(uplink_ms, downlink_ms),
        gcs_output=list(run.lines),
    )


def fly_api(
    sitl: ArduCopterSitl, gcs_port: int, out_dir: Path, start_sim: Callable[..., SimProcess]
) -> Flight:
    """The same mission through the HTTP API: ``delaygcs serve`` listening on udp
    127.0.0.1:``gcs_port``, ``POST /vehicles`` SITL's TCP SERIAL0, ``POST /missions``, polled
    to its end; the summary is the mission's ``metrics``."""
    http_port = free_port(socket.SOCK_STREAM)
    data_dir = out_dir / "serve"
    serve = _start_delaygcs(serve_args(gcs_port, http_port, data_dir), "serve: ready", 30.0)
    try:
        with httpx.Client(base_url=f"http://{LOCALHOST}:{http_port}", timeout=30.0) as c:
            r = c.post("/vehicles", json={"address": sitl.serial0_address})
            assert r.status_code in (200, 201), r.text
            intruder = start_intruder(start_sim, gcs_port, out_dir)
            # serve asks a vehicle for the view streams it does not send (ArduPilot sends no
            # position on a port until asked): both show a position before any mission
            wait_until(lambda: vehicles_heard(c, (1, 2)), 30, "both positions on /vehicles")
            r = post_mission(c, "avoidance", timeout_s=RUN_TIMEOUT_S)
            assert r.status_code == 201, r.text
            mission_id = r.json()["id"]

            def ended() -> bool:
                return c.get(f"/missions/{mission_id}").json()["status"] not in ACTIVE_STATES

            wait_until(ended, RUN_TIMEOUT_S + 30.0, "the mission's end")
            m = c.get(f"/missions/{mission_id}").json()
    finally:
        serve.stop()
    metrics = m["metrics"]
    summary = {
        "status": "goal_reached" if metrics["goal_reached"] else m["status"],
        "reason": m["reason"],
        "steps": metrics["step"],
        "mission_time_s": (m["ended_unix"] or 0.0) - (m["started_unix"] or 0.0),
        "min_separation_m": metrics["min_separation_m"],
        "setpoint": metrics["setpoint"],
        "velocity_lead_steps": metrics["velocity_lead_steps"],
        "tracking": metrics["tracking"],
        "autopilot_params": metrics["autopilot_params"],
    }
    return collect(
        sitl,
        summary,
        data_dir / "missions" / mission_id / "steps.jsonl",
        intruder,
        out_dir,
        injected_ms=(0.0, 0.0),
        gcs_output=list(serve.lines),
    )


def start_intruder(
    start_sim: Callable[..., SimProcess], gcs_port: int, out_dir: Path
) -> SimProcess:
    """Our simulator as the intruder (sysid 2), sending to 127.0.0.1:``gcs_port``, its truth
    in ``out_dir / "truth_intruder.jsonl"``."""
    return start_sim(
        *cli_options(
            role="intruder",
            sysid=2,
            port=0,
            gcs=local_addr(gcs_port),
            truth=out_dir / "truth_intruder.jsonl",
        ),
        f"--home={home_arg(SITL_HOME)}",  # "=": a home south of the equator starts with "-"
        "--param",
        f"SIM_INTR_DELAY_S={INTRUDER_DELAY_S:g}",
    )


def collect(
    sitl: ArduCopterSitl,
    summary: dict[str, Any],
    steps_path: Path,
    intruder: SimProcess,
    out_dir: Path,
    *,
    injected_ms: tuple[float, float],
    gcs_output: list[str],
) -> Flight:
    """The truths (SITL's kept :data:`TRUTH_AFTER_S` past the end) and the GCS's steps."""
    sitl.truth.wait_until(time.time() + TRUTH_AFTER_S, TRUTH_AFTER_S + 5.0)
    intruder.stop()
    steps = list(read_jsonl(steps_path)) if steps_path.exists() else []
    # the truth in the frame the GCS logs in: the step log's mission frame where it says
    # one (it is the controlled vehicle's own frame), else SITL's EKF origin
    truth = sitl.truth.track()
    frame = mission_frame_origin(steps)
    if frame is not None:
        truth = dataclasses.replace(truth, origin=frame)
    # kept beside the step log, for a failure to be looked into afterwards
    np.savez(
        out_dir / "truth_own.npz",
        t_unix=truth.t_unix,
        pos_ned_m=truth.pos_ned_m,
        vel_ned_m_s=truth.vel_ned_m_s,
    )
    recs = [r for r in read_jsonl(out_dir / "truth_intruder.jsonl") if r.get("sysid") == 2]
    return Flight(
        summary=summary,
        steps=steps,
        truth=truth,
        intruder_t_unix=np.array([r["t_unix"] for r in recs]),
        # the intruder's truth is in its own frame, about its origin (its --home)
        intruder_pos_ned_m=np.array(
            [change_origin(np.array(r["pos_ned_m"]), truth_origin(r), truth.origin) for r in recs]
        ).reshape(-1, 3),
        intruder_vel_ned_m_s=np.array([r["vel_ned_m_s"] for r in recs]).reshape(-1, 3),
        link_own_ms=sitl.truth.link_delay_ms(),
        sitl=sitl.describe(),
        ekf_origin=sitl.truth.track().origin,
        injected_uplink_ms=injected_ms[0],
        injected_downlink_ms=injected_ms[1],
        gcs_output=gcs_output,
    )


def mission_frame_origin(steps: list[dict[str, Any]]) -> Home | None:
    """The origin of the mission frame the step log says it is in (None: it does not say)."""
    frame = steps[0].get("frame") if steps else None
    if not frame:
        return None
    o = frame["origin"]
    return Home(lat_deg=o["lat_deg"], lon_deg=o["lon_deg"], alt_m=o["alt_amsl_m"])


def truth_origin(record: dict[str, Any]) -> Home:
    """The origin of a ``delaygcs sim --truth`` record's frame (older files: the --home)."""
    o = record.get("origin")
    if not o:
        return SITL_HOME
    return Home(lat_deg=o["lat_deg"], lon_deg=o["lon_deg"], alt_m=o["alt_m"])


# ------------------------------------------------------------------------------ figures
def _f(v: float | None, fmt: str = ".2f") -> str:
    return "-" if v is None else format(v, fmt)


def delay_checks(fl: Flight) -> list[Check]:
    """Measured downlink/uplink in every step against injected + the link's own delay."""
    own = fl.link_own_ms or 0.0
    out = []
    for key, injected in (
        ("downlink_ms", fl.injected_downlink_ms),
        ("uplink_ms", fl.injected_uplink_ms),
    ):
        vals = np.array([s["delays"][key] for s in fl.steps if s["delays"][key] is not None])
        missing = len(fl.steps) - vals.size
        expected = injected + own
        if vals.size == 0:
            out.append(Check(f"{key} measured", "none", f"{expected:.1f} +/- 30", False))
            continue
        dev = float(np.max(np.abs(vals - expected)))
        out.append(
            Check(
                f"{key} measured (median, min..max)",
                f"{np.median(vals):.1f} ({vals.min():.1f}..{vals.max():.1f}); "
                f"max |dev| {dev:.1f}; {missing} steps without",
                f"{injected:g} + {own:.1f} own, +/- {DELAY_TOLERANCE_MS:g}",
                dev <= DELAY_TOLERANCE_MS,
            )
        )
    return out


def own_error(fl: Flight) -> tuple[np.ndarray, float, float]:
    """The own-measurement error of every step (m), and the best time shift of the truth
    (s, truth at the claimed time + shift fits best) with its rms error (m)."""
    t = np.array([s["own"]["meas_step_t_unix"] for s in fl.steps])
    claimed = np.array([s["own"]["pos_ned_m"] for s in fl.steps])
    true_pos, _ = fl.truth.at(t)
    err = np.linalg.norm(claimed - true_pos, axis=1)
    t0, t1 = fl.truth.span()
    best = (0.0, float(np.sqrt(np.mean(err**2))))
    for shift in np.arange(-2.0, 2.0 + 1e-9, 0.01):
        if t.min() + shift < t0 or t.max() + shift > t1:
            continue
        p, _ = fl.truth.at(t + shift)
        rms = float(np.sqrt(np.mean(np.sum((claimed - p) ** 2, axis=1))))
        if rms < best[1]:
            best = (float(shift), rms)
    return err, best[0], best[1]


def settling(truth: TruthTrack, t_start: float) -> tuple[float | None, float | None, float]:
    """First entry into the goal tolerance and the first 2-s stay that starts within 5 s of it.

    Returns (entry time, start of that stay; both s after ``t_start``, None if none) and the
    largest distance to the goal after the first entry, m.
    """
    sel = truth.t_unix >= t_start
    t = truth.t_unix[sel]
    d = np.linalg.norm(truth.pos_ned_m[sel] - GOAL_NED_M, axis=1)
    inside = d <= MISSION.goal_tolerance_m
    if not inside.any():
        return None, None, float("nan")
    i_in = int(np.argmax(inside))
    t_in = float(t[i_in])
    settle: float | None = None
    i = i_in
    while i < t.size and t[i] <= t_in + SETTLE_WITHIN_S:
        if inside[i]:
            j = i
            while j + 1 < t.size and inside[j + 1]:
                j += 1
            if t[j] - t[i] >= SETTLE_HOLD_S:
                settle = float(t[i])
                break
            i = j + 1
        else:
            i += 1
    return (
        t_in - t_start,
        None if settle is None else settle - t_start,
        float(d[i_in:].max()),
    )


def closest_pass(fl: Flight) -> tuple[float, float]:
    """True closest distance between the two vehicles (m) and when (Unix s)."""
    ti = fl.intruder_t_unix
    sel = (fl.truth.t_unix >= ti[0]) & (fl.truth.t_unix <= ti[-1])
    t = fl.truth.t_unix[sel]
    own = fl.truth.pos_ned_m[sel]
    intr = np.column_stack([np.interp(t, ti, fl.intruder_pos_ned_m[:, i]) for i in range(3)])
    d = np.linalg.norm(own - intr, axis=1)
    k = int(np.argmin(d))
    return float(d[k]), float(t[k])


def evaluate_flight(title: str, fl: Flight) -> list[Check]:
    """Every figure of the module notes, printed as a table; the checks."""
    s = fl.summary
    print(f"\n=== {title} ===")
    print(fl.sitl)
    offset = change_origin(np.zeros(3), fl.ekf_origin, fl.truth.origin)
    said = "the step log's" if mission_frame_origin(fl.steps) is not None else "SITL's EKF origin"
    print(
        f"frame: about {fl.truth.origin} ({said}); SITL's EKF origin "
        f"{np.round(offset, 3).tolist()} m in it"
    )
    print(
        f"GCS: status {s['status']} ({s['reason']}), {s['steps']} steps, "
        f"{_f(s['mission_time_s'], '.1f')} s in the loop, "
        f"summary delays {s.get('measured_delays_ms')}, "
        f"measured min separation {_f(s['min_separation_m'])} m"
    )
    print(f"GCS setpoints {s.get('setpoint')}; tracking {s.get('tracking')}")
    print(f"autopilot parameters set for the mission: {s.get('autopilot_params')}")
    if not fl.steps:
        print("\n".join(fl.gcs_output[-30:]))
        return [Check("mission flown", "no steps", ">= 1 step", False)]
    if s["status"] != "goal_reached":
        print("GCS output (tail):\n" + "\n".join(fl.gcs_output[-15:]))
    t_start, t_end = fl.steps[0]["t_unix"], fl.steps[-1]["t_unix"]
    checks = delay_checks(fl)
    rtt = [x["delays"]["rtt_ms"] for x in fl.steps if x["delays"]["rtt_ms"] is not None]
    print(
        f"link's own delay (SERIAL1 TIMESYNC rtt/2): {_f(fl.link_own_ms)} ms; "
        f"GCS rtt median {_f(float(np.median(rtt)) if rtt else None, '.1f')} ms "
        f"(injected round trip {fl.injected_uplink_ms + fl.injected_downlink_ms:g} ms)"
    )

    err, shift, shift_rms = own_error(fl)
    checks.append(
        Check(
            "own-measurement error (max; rms, p95)",
            f"{err.max():.2f}; {np.sqrt(np.mean(err**2)):.2f}, {np.percentile(err, 95):.2f} m",
            f"< {OWN_ERROR_MAX_M:g} m",
            bool(err.max() < OWN_ERROR_MAX_M),
        )
    )
    print(
        f"own measurement: best fit with the truth {shift:+.2f} s from the claimed time "
        f"(rms {shift_rms:.2f} m there); claimed ages median "
        f"{np.median([x['own']['age_s'] for x in fl.steps]):.3f} s"
    )

    sel = (fl.truth.t_unix >= t_start) & (fl.truth.t_unix <= t_end)
    vel = fl.truth.vel_ned_m_s[sel]
    v_h = float(horizontal_speed_m_s(vel).max()) if vel.size else float("nan")
    v_axis = float(np.abs(vel[:, :2]).max()) if vel.size else float("nan")
    limit = (1.0 + SPEED_OVER_CAP) * CAP_HORIZONTAL_M_S
    checks.append(
        Check(
            "max horizontal speed (max per axis)",
            f"{v_h:.2f} ({v_axis:.2f}) m/s",
            f"<= {limit:.2f} (cap {CAP_HORIZONTAL_M_S:.2f}, {CAP_PER_AXIS_M_S:g}/axis)",
            bool(v_h <= limit),
        )
    )

    t_in, t_settle, overshoot = settling(fl.truth, t_start)
    within = None if t_in is None or t_settle is None else t_settle - t_in
    checks.append(
        Check(
            "goal: first entry; 2-s stay starts",
            f"{_f(t_in, '.1f')} s; {_f(within, '.1f')} s after "
            f"(max dist after entry {overshoot:.2f} m)",
            f"stay within {SETTLE_WITHIN_S:g} s, tol {MISSION.goal_tolerance_m:g} m",
            within is not None and within <= SETTLE_WITHIN_S,
        )
    )

    checks.append(
        Check(
            "goal: farthest after first entry",
            f"{overshoot:.2f} m (velocity lead {s.get('velocity_lead_steps')} steps)",
            f"<= {GOAL_OVERSHOOT_MAX_M:g} m",
            bool(overshoot <= GOAL_OVERSHOOT_MAX_M),
        )
    )

    d_min, t_min = closest_pass(fl)
    checks.append(
        Check(
            "true closest pass (when)",
            f"{d_min:.2f} m ({t_min - t_start:+.1f} s)",
            f">= {MISSION.safety_radius_m:g} m",
            d_min >= MISSION.safety_radius_m,
        )
    )
    moving = horizontal_speed_m_s(fl.intruder_vel_ned_m_s) > 0.2
    if moving.any():
        head = t_start - float(fl.intruder_t_unix[int(np.argmax(moving))])
        print(f"intruder head start {head:.1f} s (thesis {thesis.INTRUDER_HEAD_START_S:g} s)")

    width = max(len(c.name) for c in checks)
    print(f"{'figure':<{width}}  {'measured':<60}  {'limit':<40}  ok")
    for c in checks:
        print(f"{c.name:<{width}}  {c.measured:<60}  {c.limit:<40}  {'ok' if c.ok else 'FAIL'}")
    return checks


def assert_checks(checks: list[Check]) -> None:
    """Every check must hold; the failed ones are listed together with their figures."""
    failed = [f"{c.name}: {c.measured} (limit {c.limit})" for c in checks if not c.ok]
    assert not failed, "issue 16 acceptance not met:\n" + "\n".join(failed)


# -------------------------------------------------------------------------------- tests
def test_direct_tcp(
    tmp_path: Path,
    arducopter: Callable[..., ArduCopterSitl],
    udp_port: Callable[[], int],
    delaygcs: Callable[..., DelaygcsProcess],
    start_sim: Callable[..., SimProcess],
) -> None:
    """SITL's SERIAL0 over TCP straight to the GCS; nothing injected."""
    sitl = arducopter()
    fl = fly(
        sitl,
        udp_port(),
        tmp_path,
        delaygcs,
        start_sim,
        uplink_ms=0.0,
        downlink_ms=0.0,
        more_listen=(sitl.serial0_address,),
    )
    assert_checks(evaluate_flight("ArduCopter SITL direct (tcp), nothing injected", fl))


def test_through_proxy(
    tmp_path: Path,
    arducopter: Callable[..., ArduCopterSitl],
    udp_port: Callable[[], int],
    delaygcs: Callable[..., DelaygcsProcess],
    start_sim: Callable[..., SimProcess],
    start_proxy: Callable[..., SimProcess],
) -> None:
    """The README's recipe: SITL's TCP SERIAL0 through ``delaygcs proxy --vehicle
    tcp:127.0.0.1:PORT`` at 150 ms up / 300 ms down; the GCS plans with those as its floors."""
    up_ms, down_ms = 150.0, 300.0
    gcs_port = udp_port()
    sitl = arducopter()
    proxy = start_proxy(
        "--vehicle",
        f"tcp:{local_addr(sitl.ports[0])}",
        "--gcs",
        local_addr(gcs_port),
        "--uplink-ms",
        str(up_ms),
        "--downlink-ms",
        str(down_ms),
    )
    fl = fly(
        sitl,
        gcs_port,
        tmp_path,
        delaygcs,
        start_sim,
        uplink_ms=up_ms,
        downlink_ms=down_ms,
        floors_ms=(up_ms, down_ms),
    )
    checks = evaluate_flight("ArduCopter SITL through delaygcs proxy --vehicle tcp: 150/300", fl)
    assert proxy_stats(proxy)["tcp_connects"] >= 1
    assert_checks(checks)


def test_through_api(
    tmp_path: Path,
    arducopter: Callable[..., ArduCopterSitl],
    udp_port: Callable[[], int],
    start_sim: Callable[..., SimProcess],
) -> None:
    """``delaygcs serve``: SITL's SERIAL0 connected by ``POST /vehicles`` (TCP), the mission
    by ``POST /missions`` with the API's defaults; nothing injected."""
    sitl = arducopter()
    fl = fly_api(sitl, udp_port(), tmp_path, start_sim)
    assert_checks(
        evaluate_flight("ArduCopter SITL through the HTTP API (tcp), nothing injected", fl)
    )

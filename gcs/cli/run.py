"""``delaygcs run avoidance|tracking``: fly a mission over real MAVLink (:mod:`gcs.live.runner`)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

from gcs.cli.common import (
    Option,
    add_mission_arguments,
    add_options,
    mission_fields,
    on_stop_signals,
    parse_lat_lon_alt,
)

if TYPE_CHECKING:
    from gcs.core.mission import MissionConfig
    from gcs.geo import Home


def _goal(text: str) -> tuple[float, float, float]:
    parts = [float(p) for p in text.split(",")]
    if len(parts) != 3:
        raise argparse.ArgumentTypeError("--goal takes N,E,D in metres")
    return (parts[0], parts[1], parts[2])


def _sysids(text: str) -> list[int]:
    try:
        out = [int(p) for p in text.split(",") if p.strip()]
    except ValueError as exc:
        raise argparse.ArgumentTypeError("--intruder takes SYSID[,SYSID...]") from exc
    if not out or not all(1 <= s <= 255 for s in out):
        raise argparse.ArgumentTypeError("--intruder takes sysids 1..255")
    return out


def _icaos(text: str) -> list[int]:
    try:
        out = [int(p, 16) for p in text.split(",") if p.strip()]
    except ValueError as exc:
        raise argparse.ArgumentTypeError("--adsb-ignore takes hex ICAO[,ICAO...]") from exc
    if not all(0 <= a < 1 << 24 for a in out):
        raise argparse.ArgumentTypeError("--adsb-ignore takes 24-bit ICAO addresses")
    return out


_LIMIT_OPTIONS: tuple[Option, ...] = (
    ("--timeout-s", float, 120.0, "give up after, s"),
    ("--duration-s", float, 25.0, "tracking: length of the mission, s"),
    (
        "--infeasible-hold-s",
        float,
        3.0,
        "end with infeasible-hold after no safe plan for this long, s",
    ),
    (
        "--stale-limit-s",
        float,
        10.0,
        "end the mission (vehicle_lost) when the controlled vehicle has "
        "sent no heartbeat for this long, s (>= 1; shorter link outages "
        "are held through and resumed; default 10)",
    ),
    (
        "--max-resumes",
        int,
        5,
        "switch a vehicle that holds after a link loss back to "
        "OFFBOARD/GUIDED at most this often (0: a hold ends the mission)",
    ),
    (
        "--position-wait-s",
        float,
        90.0,
        "wait this long for each vehicle's first position (an autopilot's EKF: ArduCopter "
        "about 42 s after boot), saying so every 5 s, s",
    ),
    ("--log-dir", Path, None, "write steps.jsonl and mission.tlog here"),
)
"""How long a mission may take and hold, and where its logs go: (flag, type, default, help)."""


def _add_autopilot_arguments(parser: argparse.ArgumentParser) -> None:
    """How the vehicle is asked to fly the plan (:mod:`gcs.live.guided`) and to its start."""
    parser.add_argument(
        "--setpoint",
        choices=("auto", "pos_vel_acc", "vel_acc", "vel"),
        default="auto",
        help="what the setpoints carry (default auto: velocity for ArduPilot, position + "
        "velocity + acceleration otherwise)",
    )
    parser.add_argument(
        "--velocity-lead-steps",
        type=int,
        default=None,
        metavar="N",
        help="with velocity setpoints, send the plan's velocity N steps past the effect step, "
        "ahead of the autopilot's own shaping (default by autopilot: 2 for ArduCopter, else 0)",
    )
    parser.add_argument(
        "--no-guided-limits",
        action="store_true",
        help="leave the autopilot's guided-mode speed and acceleration limits alone "
        "(default: set to the plan's for the mission, its own put back after)",
    )
    parser.add_argument(
        "--goto-start",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="after take-off fly to the mission's start and hold there before the intruders "
        "are waited for (an autopilot takes off where it stands); default: on for the "
        "thesis geometry (avoidance to the thesis goal), off otherwise",
    )


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``delaygcs run``."""
    from gcs import thesis

    parser.add_argument("mission", choices=("avoidance", "tracking"))
    parser.add_argument(
        "--listen",
        action="append",
        default=None,
        metavar="ADDRESS",
        help="link address, repeatable (default udpin:0.0.0.0:14550)",
    )
    parser.add_argument("--controlled", type=int, default=1, metavar="SYSID")
    parser.add_argument(
        "--intruder",
        type=_sysids,
        action="append",
        default=None,
        metavar="SYSID[,SYSID...]",
        help="intruder sysids, comma-separated and/or repeatable (default 2, "
        "none with --adsb-intruders)",
    )
    parser.add_argument(
        "--adsb-intruders",
        type=int,
        default=0,
        metavar="K",
        help="also take up to K ADS-B tracks relayed by the controlled "
        "vehicle (ADSB_VEHICLE) as intruders (default 0: ignore ADS-B)",
    )
    parser.add_argument(
        "--adsb-ignore",
        type=_icaos,
        action="append",
        default=None,
        metavar="ICAO[,ICAO...]",
        help="hex ICAO addresses never taken as ADS-B intruders (e.g. the "
        "transponders of intruders already tracked by telemetry)",
    )
    parser.add_argument(
        "--goal",
        type=_goal,
        default=thesis.GOAL_NED_M,
        metavar="N,E,D",
        help="avoidance goal, NED m (default Table 3.1's)",
    )
    parser.add_argument("--uplink-ms", type=float, default=100.0, help="uplink delay bound, ms")
    parser.add_argument("--downlink-ms", type=float, default=100.0, help="downlink delay bound, ms")
    parser.add_argument(
        "--model",
        choices=("double_integrator3", "quadrotor12"),
        default=None,
        help="MPC model (default: the live model, gcs.live.config.LIVE_MODEL)",
    )
    add_mission_arguments(parser)
    parser.add_argument(
        "--horizon-steps",
        type=int,
        default=None,
        metavar="N",
        help="MPC horizon, steps (default: the stopping time from the speed cap, 15 at "
        "0.1 s; a shorter one needs --allow-short-horizon)",
    )
    parser.add_argument(
        "--allow-short-horizon",
        action="store_true",
        help="fly a horizon shorter than the stopping time (e.g. the thesis' 9 steps)",
    )
    parser.add_argument(
        "--origin",
        type=parse_lat_lon_alt,
        default=None,
        metavar="LAT,LON,ALT",
        help="the mission frame's origin (deg, deg, m AMSL, e.g. --origin -35.36,149.16,584); "
        "default the controlled vehicle's own EKF origin",
    )
    _add_autopilot_arguments(parser)
    add_options(parser, _LIMIT_OPTIONS)
    parser.add_argument(
        "--signing-key-file",
        type=Path,
        default=None,
        metavar="FILE",
        help="MAVLink 2 signing: FILE holds a passphrase, the key is its "
        "SHA-256 (as MAVProxy's 'signing setup'); sign every command, "
        "accept only telemetry signed with it (default: "
        "$DELAYGCS_SIGNING_KEY_FILE, else the passphrase in "
        "$DELAYGCS_SIGNING_KEY, else no signing)",
    )
    parser.add_argument(
        "--json",
        action="store_true",
        help="print the summary as JSON (progress lines go to stderr)",
    )


def run(args: argparse.Namespace) -> int:
    """Fly the mission; exit 0 when it ended as planned (goal reached / tracking completed)
    and its measurements never showed a separation below the safety radius, else 1."""
    import asyncio
    import sys

    from gcs import console
    from gcs.link.address import DEFAULT_LISTEN
    from gcs.link.adsb import AdsbConfig
    from gcs.link.signing import key_from_environment, key_id
    from gcs.live.config import MissionSummary, RunnerConfig
    from gcs.live.runner import MissionRunner

    try:
        signing_key = key_from_environment(args.signing_key_file)
    except ValueError as exc:  # the message names the file or variable, never the key
        console.emit(f"run: error: {exc}")
        return 2

    try:
        mission = _mission(args)
        config = RunnerConfig(
            mission=mission,
            allow_short_horizon=args.allow_short_horizon,
            listen=tuple(args.listen or (DEFAULT_LISTEN,)),
            controlled_sysid=args.controlled,
            intruder_sysids=tuple(
                s
                for group in (args.intruder or ([] if args.adsb_intruders else [[2]]))
                for s in group
            ),
            adsb_intruders=args.adsb_intruders,
            adsb=AdsbConfig(
                ignore_icao=frozenset(a for group in (args.adsb_ignore or []) for a in group)
            ),
            uplink_ms=args.uplink_ms,
            downlink_ms=args.downlink_ms,
            timeout_s=args.timeout_s,
            duration_s=args.duration_s,
            infeasible_hold_steps=max(1, round(args.infeasible_hold_s / mission.dt_s)),
            stale_limit_s=args.stale_limit_s,
            position_wait_s=args.position_wait_s,
            max_resumes=args.max_resumes,
            log_dir=args.log_dir,
            origin=None if args.origin is None else _origin(*args.origin),
            setpoint=args.setpoint,
            velocity_lead_steps=args.velocity_lead_steps,
            guided_limits=not args.no_guided_limits,
            goto_start=args.goto_start,
        )
    except ValueError as exc:
        console.emit(f"run: error: {exc}")
        return 2
    # with --json stdout carries only the summary; progress still goes to stderr
    stream = sys.stderr if args.json else None
    progress = lambda line: console.emit(f"run: {line}", stream=stream)  # noqa: E731
    runner = MissionRunner(config, progress=progress, signing_key=signing_key)
    if signing_key is not None:
        progress(f"MAVLink signing on (key id {key_id(signing_key)})")

    async def main() -> MissionSummary:
        on_stop_signals(runner.stop)
        return await runner.run()

    try:
        summary = asyncio.run(main())
    except OSError as exc:
        console.emit(f"run: error: {exc}")
        return 1
    if summary.violation != "none":  # before the summary: --json's is the last line
        console.emit(
            f"run: the measurements show a {summary.violation.replace('_', ' ')} violation "
            f"(status {summary.status}): not a success",
            stream=sys.stderr,
        )
    if args.json:
        console.emit_json(summary.as_dict())
    else:
        row = summary.as_dict()
        for nested in (
            "measured_delays_ms",
            "tracking",
            "autopilot_params",
            "separation",
            "estimator_resets",
        ):
            row.pop(nested)
        if summary.estimator_resets:
            console.emit(f"run: estimator resets by sysid: {summary.estimator_resets}")
        console.emit_table([row], title="mission summary")
        console.emit(f"run: measured delays (ms): {summary.measured_delays_ms}")
        t = summary.tracking
        if t.get("max_speed_h_m_s") is not None:
            console.emit(
                f"run: tracking ({summary.setpoint}): max horizontal speed "
                f"{t['max_speed_h_m_s']:.2f} m/s (cap {t['cap_h_m_s']:.2f}, "
                f"{t['over_cap_steps']} steps over by >10 %); position error max "
                f"{_or_dash(t['max_pos_error_m'])} m, rms {_or_dash(t['rms_pos_error_m'])} m"
            )
        for name, p in summary.autopilot_params.items():
            console.emit(
                f"run: {name} {p['vehicle']:g} -> {p['mission']:g} for the mission"
                f"{'' if p['restored'] else ' (NOT put back)'}"
            )
        for sysid, sep in summary.separation.items():
            console.emit(
                f"run: intruder {sysid}: min measured separation {sep['min_separation_m']:.2f} m, "
                f"{sep['below_safety_radius_count']} steps below the safety radius, "
                f"{sep['below_collision_count']} below the collision distance"
            )
    if summary.violation != "none":
        return 1
    return 0 if summary.status in ("goal_reached", "completed") else 1


def _mission(args: argparse.Namespace) -> MissionConfig:
    """The mission the arguments ask for (raises ``ValueError`` for a bad one)."""
    from dataclasses import replace

    from gcs.live.config import LIVE_MODEL, live_mission

    mission = live_mission(
        kind=args.mission,
        model=args.model or LIVE_MODEL,
        goal_ned_m=args.goal,
        **mission_fields(args),
    )
    if args.horizon_steps is not None:
        mission = replace(mission, horizon_steps=args.horizon_steps)
    return mission


def _or_dash(v: object) -> str:
    return "-" if not isinstance(v, float) else f"{v:.2f}"


def _origin(lat_deg: float, lon_deg: float, alt_m: float) -> Home:
    from gcs.geo import Home

    return Home(lat_deg=lat_deg, lon_deg=lon_deg, alt_m=alt_m)

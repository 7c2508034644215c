"""``delaygcs sim``: SITL quadrotor(s) speaking MAVLink 2 over UDP, with injectable latency.

Examples::

    delaygcs sim --sysid 1 --role controlled --port 18570
    delaygcs sim --vehicles controlled,intruder --port 18570 --uplink-ms 100 --downlink-ms 200
    delaygcs sim --autopilot ardupilot --speedup 5 --truth truth.jsonl
    delaygcs sim --vehicles controlled,intruder --param SIM_INTR_DELAY_S=8
    delaygcs sim --vehicles controlled,intruder --param SIM_INTR_PATH=1 --param SIM_INTR_DELAY_S=12
    delaygcs sim --vehicles controlled,intruder,intruder,intruder --param SIM_ADSB_OUT=1 \\
        --vehicle-param 4:SIM_TELEM_OFF=1

``SIM_ADSB_OUT=1`` makes the controlled vehicle report every other vehicle as
ADSB_VEHICLE traffic (:mod:`vehicle_sim.adsb`); ``--vehicle-param
4:SIM_TELEM_OFF=1`` silences sysid 4's own telemetry, so it is seen only as
ADS-B traffic.

``SIM_INTR_DELAY_S`` keeps the intruder hovering at its start for that many
simulation seconds (the controlled vehicle needs about 8 s to arm and climb), so
one process gives a timed encounter; ``SIM_INTR_PATH=1`` flies the tracking
scenario's path (:data:`vehicle_sim.scenarios.TRACKING_BEHAVIOUR_WAYPOINTS`) with the
controlled vehicle starting behind the intruder.

``--signing-key-file FILE`` (or ``DELAYGCS_SIGNING_KEY_FILE`` /
``DELAYGCS_SIGNING_KEY``, see :func:`gcs.link.signing.key_from_environment`)
turns MAVLink 2 signing on for every vehicle: the file holds a passphrase, the
key is its SHA-256 as MAVProxy's ``signing setup PASSPHRASE`` derives it.
Unsigned, wrongly signed and replayed frames are refused and counted. Without
a key a vehicle can still be provisioned at run time with SETUP_SIGNING
(MAVProxy ``signing setup PASSPHRASE``). Only the key's id is ever printed.

On start it prints one line per vehicle (``sim: sysid=1 role=controlled
autopilot=px4 udp=127.0.0.1:18570 gcs=127.0.0.1:14550``), ``sim: signing
key_id=1a2b3c4d`` or ``sim: signing off``, and then ``sim: ready``;
SIGINT/SIGTERM stop it cleanly and it prints its counters.
"""

from __future__ import annotations

import argparse
import dataclasses
from typing import Any

from gcs.cli.common import (
    Option,
    add_delay_arguments,
    add_options,
    add_signing_argument,
    parse_addr,
    parse_lat_lon_alt,
    parse_value,
    run_service,
    signing_key,
)


def _gcs_addr(text: str) -> tuple[str, int] | None:
    return None if text.lower() == "none" else parse_addr(text)


def _param(text: str) -> tuple[str, float]:
    name, sep, value = text.partition("=")
    if not sep:
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE, got {text!r}")
    return name.strip().upper(), parse_value(value, float, f"bad value in {text!r}")


def _vehicle_param(text: str) -> tuple[int, str, float]:
    sysid, sep, rest = text.partition(":")
    if not sep:
        raise argparse.ArgumentTypeError(f"expected SYSID:NAME=VALUE, got {text!r}")
    sid = parse_value(sysid, int, f"bad sysid in {text!r}")
    name, value = _param(rest)
    return sid, name, value


_ROLES = ("controlled", "intruder")
"""What a simulated vehicle is (``--role``, ``--vehicles``)."""

_GCS_ADDR = ("127.0.0.1", 14550)
"""Where vehicles send their telemetry by default: the GCS port of the ecosystem."""

_SOCKET_OPTIONS: tuple[Option, ...] = (
    ("--gcs", _gcs_addr, _GCS_ADDR, "GCS address telemetry goes to (HOST:PORT or 'none')"),
    ("--bind", str, "127.0.0.1", "local address to bind"),
    ("--port", int, 18570, "local UDP port of the (first) vehicle; 0 = any free port"),
)
"""Where the vehicles' UDP sockets send and bind: (flag, type, default, help)."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``delaygcs sim``."""
    parser.add_argument("--sysid", type=int, default=1, help="(first) MAVLink system id")
    parser.add_argument(
        "--role", choices=_ROLES, default="controlled", help="role of a single vehicle"
    )
    parser.add_argument(
        "--vehicles",
        default=None,
        help="several vehicles, e.g. 'controlled,intruder' (sysids and ports "
        "count up from --sysid and --port)",
    )
    parser.add_argument(
        "--autopilot",
        choices=("px4", "ardupilot"),
        default="px4",
        help="firmware whose MAVLink flavour is mimicked",
    )
    add_options(parser, _SOCKET_OPTIONS)
    add_delay_arguments(parser)
    parser.add_argument(
        "--speedup",
        type=float,
        default=1.0,
        help="simulation speed-up (physics, streams, timeouts and delays)",
    )
    parser.add_argument(
        "--truth", default=None, metavar="FILE", help="write ground truth as JSON Lines"
    )
    parser.add_argument(
        "--home",
        type=parse_lat_lon_alt,
        default=None,
        metavar="LAT,LON,ALT",
        help="home position (deg, deg, m AMSL)",
    )
    parser.add_argument(
        "--param",
        type=_param,
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="start value of a parameter (repeatable)",
    )
    parser.add_argument(
        "--vehicle-param",
        type=_vehicle_param,
        action="append",
        default=[],
        metavar="SYSID:NAME=VALUE",
        help="start value of a parameter of one vehicle only (repeatable), e.g. 4:SIM_TELEM_OFF=1",
    )
    parser.add_argument("--seed", type=int, default=0, help="seed of all random draws")
    add_signing_argument(parser)


def build_config(args: argparse.Namespace) -> Any:
    """The :class:`~vehicle_sim.runner.SimConfig` the arguments describe."""
    from gcs.geo import Home
    from vehicle_sim.runner import SimConfig, scenario_vehicles

    if args.vehicles:
        roles = tuple(r.strip() for r in args.vehicles.split(",") if r.strip())
        bad = [r for r in roles if r not in _ROLES]
        if bad or not roles:
            raise ValueError(f"--vehicles takes controlled/intruder names, got {args.vehicles!r}")
    else:
        roles = (args.role,)
    params: dict[str, float] = {
        "SIM_LAT_UP_MS": args.uplink_ms,
        "SIM_LAT_DN_MS": args.downlink_ms,
        "SIM_JITTER_MS": args.jitter_ms,
        "SIM_LOSS_UP": args.loss_up,
        "SIM_LOSS_DN": args.loss_down,
        "SIM_REORDER": 1.0 if args.reorder else 0.0,
        "SIM_DUP_PCT": getattr(args, "dup_pct", 0.0),
    }
    params.update(dict(args.param))
    vehicles = scenario_vehicles(
        roles, first_sysid=args.sysid, kind=args.autopilot, first_port=args.port, params=params
    )
    by_sysid: dict[int, dict[str, float]] = {}
    for sysid, name, value in getattr(args, "vehicle_param", []):
        by_sysid.setdefault(sysid, {})[name] = value
    unknown = sorted(set(by_sysid) - {v.sysid for v in vehicles})
    if unknown:
        raise ValueError(f"--vehicle-param names sysids that are not simulated: {unknown}")
    vehicles = tuple(
        dataclasses.replace(v, params={**v.params, **by_sysid[v.sysid]})
        if v.sysid in by_sysid
        else v
        for v in vehicles
    )
    home = (
        Home()
        if args.home is None
        else Home(lat_deg=args.home[0], lon_deg=args.home[1], alt_m=args.home[2])
    )
    return SimConfig(
        vehicles=vehicles,
        bind_host=args.bind,
        gcs_addr=args.gcs,
        speedup=args.speedup,
        home=home,
        truth_path=args.truth,
        seed=args.seed,
        signing_key=signing_key(args),
    )


def run(args: argparse.Namespace) -> int:
    """Run the simulator until SIGINT/SIGTERM."""
    from gcs.console import emit
    from gcs.link.signing import key_id
    from vehicle_sim.runner import SimRunner

    def started(runner: SimRunner, bound: list[tuple[int, tuple[str, int]]]) -> None:
        config = runner.config
        gcs = "none" if config.gcs_addr is None else f"{config.gcs_addr[0]}:{config.gcs_addr[1]}"
        for spec, (_sysid, (host, port)) in zip(config.vehicles, bound, strict=True):
            emit(
                f"sim: sysid={spec.sysid} role={spec.role} autopilot={spec.kind} "
                f"udp={host}:{port} gcs={gcs}"
            )
        key = config.signing_key
        emit("sim: signing off" if key is None else f"sim: signing key_id={key_id(key)}")
        emit(f"sim: ready speedup={config.speedup:g}")

    return run_service(
        "sim",
        lambda: SimRunner(build_config(args)),  # SimRunner validates the parameters
        started,
        lambda runner: {"sim_stats": runner.stats()},
    )

"""``delaygcs proxy``: the simulator's delay line between any GCS and any MAVLink vehicle.

Example (ArduPilot SITL started with ``--out udp:127.0.0.1:14560``)::

    delaygcs proxy --listen 127.0.0.1:14560 --gcs 127.0.0.1:14550 \\
        --uplink-ms 100 --downlink-ms 200 --jitter-ms 20

A vehicle that serves TCP (ArduPilot SITL's SERIAL0, ``tcp:127.0.0.1:5760``) is
connected to with ``--vehicle tcp:HOST:PORT`` (then ``--listen`` is not used), and
connected to again when it restarts; ``--vehicle udp:HOST:PORT`` or ``HOST:PORT`` is the
UDP vehicle's address for uplink.

``--cut-at S --cut-for T`` cuts the link (both directions drop everything) S s
after start for T s; SIGUSR1 cuts it at once for ``--cut-for`` s.

``--signing-key-file FILE`` (or ``DELAYGCS_SIGNING_KEY_FILE`` /
``DELAYGCS_SIGNING_KEY``) does not make the proxy sign anything: datagrams are
still forwarded byte for byte. It audits them: the exit report's ``signing``
part counts, per direction, the frames signed with that key (``signed_ok``),
``unsigned`` and ``bad_signature`` ones (and replays), so one can check that a
link is signed end to end.

Prints ``proxy: listen=HOST:PORT gcs_side=HOST:PORT -> gcs=HOST:PORT
vehicle=HOST:PORT`` on start (plus ``signing_audit=KEY_ID`` with a key), its
counters as JSON on SIGINT/SIGTERM.
"""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING

from gcs.cli.common import (
    add_delay_arguments,
    add_signing_argument,
    nonneg_float,
    parse_addr,
    run_service,
    signing_key,
)

if TYPE_CHECKING:
    from vehicle_sim.latency import DelayConfig
    from vehicle_sim.proxy import ProxyConfig


_ADDRESS_OPTIONS: tuple[tuple[str, tuple[str, int] | None, str], ...] = (
    ("--gcs", ("127.0.0.1", 14550), "GCS address for downlink"),
    ("--listen", ("127.0.0.1", 14560), "address the vehicle sends its telemetry to"),
    ("--gcs-bind", ("127.0.0.1", 0), "local address of the GCS-facing socket"),
)
"""The proxy's UDP addresses, each ``HOST:PORT``: (flag, default, help)."""


def parse_vehicle(text: str) -> tuple[bool, tuple[str, int]]:
    """``--vehicle``: ``tcp:HOST:PORT`` (True, a TCP server to connect to), ``udp:HOST:PORT``
    or ``HOST:PORT`` (False, the UDP address of uplink); raises ``argparse.ArgumentTypeError``."""
    kind, sep, rest = text.partition(":")
    if sep and kind in ("tcp", "udp"):
        return kind == "tcp", parse_addr(rest)
    return False, parse_addr(text)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``delaygcs proxy``."""
    parser.add_argument(
        "--vehicle",
        type=parse_vehicle,
        default=None,
        metavar="[tcp:|udp:]HOST:PORT",
        help="the vehicle: tcp:HOST:PORT connects to its TCP server (ArduPilot SITL's "
        "tcp:127.0.0.1:5760), reconnecting when it restarts; udp:HOST:PORT or HOST:PORT is "
        "its UDP address for uplink (default: wherever it sends from)",
    )
    for flag, default, help_text in _ADDRESS_OPTIONS:
        parser.add_argument(flag, type=parse_addr, default=default, help=help_text)
    add_delay_arguments(parser)
    parser.add_argument(
        "--cut-at",
        type=nonneg_float,
        default=None,
        metavar="S",
        help="cut the link S s after start",
    )
    parser.add_argument(
        "--cut-for",
        type=nonneg_float,
        default=5.0,
        metavar="T",
        help="length of a cut (--cut-at or SIGUSR1), s",
    )
    parser.add_argument("--seed", type=int, default=0, help="seed of jitter and loss draws")
    add_signing_argument(parser)


def build_config(args: argparse.Namespace) -> ProxyConfig:
    """The :class:`~vehicle_sim.proxy.ProxyConfig` the arguments describe.

    Raises
    ------
    ValueError
        A delay line out of range, or an unreadable key file or bad passphrase.
    """
    from vehicle_sim.latency import DelayConfig
    from vehicle_sim.proxy import ProxyConfig

    def delay_line(delay_ms: float, loss_pct: float) -> DelayConfig:
        # jitter, reordering and duplication are set once for both directions
        return DelayConfig(
            delay_ms=delay_ms,
            jitter_ms=args.jitter_ms,
            loss_pct=loss_pct,
            reorder=args.reorder,
            dup_pct=args.dup_pct,
        )

    vehicle_tcp, vehicle = (False, None) if args.vehicle is None else args.vehicle
    return ProxyConfig(
        listen=args.listen,
        vehicle=vehicle,
        vehicle_tcp=vehicle_tcp,
        gcs=args.gcs,
        gcs_bind=args.gcs_bind,
        uplink=delay_line(args.uplink_ms, args.loss_up),
        downlink=delay_line(args.downlink_ms, args.loss_down),
        seed=args.seed,
        cut_at_s=args.cut_at,
        cut_for_s=args.cut_for,
        signing_key=signing_key(args),
    )


def run(args: argparse.Namespace) -> int:
    """Forward until SIGINT/SIGTERM."""
    import asyncio
    import signal

    from gcs.console import emit
    from gcs.link.signing import key_id
    from vehicle_sim.proxy import LatencyProxy

    def started(proxy: LatencyProxy, bound: tuple[tuple[str, int], tuple[str, int]]) -> None:
        listen, gcs_side = bound
        config = proxy.config
        # SIGUSR1 cuts the link for --cut-for s (module docstring)
        asyncio.get_running_loop().add_signal_handler(signal.SIGUSR1, proxy.cut_now)
        veh = "auto" if config.vehicle is None else f"{config.vehicle[0]}:{config.vehicle[1]}"
        if config.vehicle_tcp:
            veh = f"tcp:{veh}"
        key = config.signing_key
        emit(
            f"proxy: listen={listen[0]}:{listen[1]} gcs_side={gcs_side[0]}:{gcs_side[1]} "
            f"-> gcs={config.gcs[0]}:{config.gcs[1]} vehicle={veh}"
            + ("" if key is None else f" signing_audit={key_id(key)}")
        )

    return run_service(
        "proxy",
        lambda: LatencyProxy(build_config(args)),
        started,
        lambda proxy: {"proxy_stats": proxy.report()},
    )

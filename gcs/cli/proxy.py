"""``delaygcs proxy``: the simulator's delay line between any GCS and any MAVLink vehicle.

Example (ArduPilot SITL started with ``--out udp:127.0.0.1:14560``)::

    delaygcs proxy --listen 127.0.0.1:14560 --gcs 127.0.0.1:14550 \\
        --uplink-ms 100 --downlink-ms 200 --jitter-ms 20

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

from gcs.cli.sim import (
    add_delay_arguments,
    add_signing_argument,
    nonneg_float,
    parse_addr,
    signing_key,
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``delaygcs proxy``."""
    parser.add_argument(
        "--vehicle",
        type=parse_addr,
        default=None,
        help="vehicle's UDP address for uplink (default: wherever it sends from)",
    )
    parser.add_argument(
        "--gcs", type=parse_addr, default=("127.0.0.1", 14550), help="GCS address for downlink"
    )
    parser.add_argument(
        "--listen",
        type=parse_addr,
        default=("127.0.0.1", 14560),
        help="address the vehicle sends its telemetry to",
    )
    parser.add_argument(
        "--gcs-bind",
        type=parse_addr,
        default=("127.0.0.1", 0),
        help="local address of the GCS-facing socket",
    )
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


def run(args: argparse.Namespace) -> int:
    """Forward until SIGINT/SIGTERM."""
    import asyncio
    import signal

    from gcs.console import emit, emit_json
    from gcs.link.signing import key_id
    from vehicle_sim.latency import DelayConfig
    from vehicle_sim.proxy import LatencyProxy, ProxyConfig

    try:
        config = ProxyConfig(
            listen=args.listen,
            vehicle=args.vehicle,
            gcs=args.gcs,
            gcs_bind=args.gcs_bind,
            uplink=DelayConfig(
                delay_ms=args.uplink_ms,
                jitter_ms=args.jitter_ms,
                loss_pct=args.loss_up,
                reorder=args.reorder,
                dup_pct=args.dup_pct,
            ),
            downlink=DelayConfig(
                delay_ms=args.downlink_ms,
                jitter_ms=args.jitter_ms,
                loss_pct=args.loss_down,
                reorder=args.reorder,
                dup_pct=args.dup_pct,
            ),
            seed=args.seed,
            cut_at_s=args.cut_at,
            cut_for_s=args.cut_for,
            signing_key=signing_key(args),
        )
    except ValueError as exc:
        emit(f"proxy: error: {exc}")
        return 2

    async def main() -> int:
        proxy = LatencyProxy(config)
        try:
            listen, gcs_side = await proxy.start()
        except OSError as exc:
            emit(f"proxy: error: cannot bind: {exc}")
            return 1
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, stop.set)
        loop.add_signal_handler(signal.SIGUSR1, proxy.cut_now)
        veh = "auto" if config.vehicle is None else f"{config.vehicle[0]}:{config.vehicle[1]}"
        emit(
            f"proxy: listen={listen[0]}:{listen[1]} gcs_side={gcs_side[0]}:{gcs_side[1]} "
            f"-> gcs={config.gcs[0]}:{config.gcs[1]} vehicle={veh}"
            + ("" if config.signing_key is None else f" signing_audit={key_id(config.signing_key)}")
        )
        await proxy.run(stop)
        emit_json({"proxy_stats": proxy.report()})
        return 0

    return asyncio.run(main())

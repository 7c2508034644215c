"""Benchmark: telemetry ingest through the MAVLink codec and the vehicle tracker.

The stream is what 50 simulated vehicles send in 2 s, one frame per datagram
from its own source address: per vehicle and second 50 LOCAL_POSITION_NED,
50 ATTITUDE, 10 GLOBAL_POSITION_INT, 10 POSITION_TARGET_LOCAL_NED and one
each of HEARTBEAT, SYS_STATUS, SYSTEM_TIME and EXTENDED_SYS_STATE
(124 messages/s per vehicle). Rows (messages per CPU second of this process,
median of ``repeats`` runs; CPU rather than wall time because the machine is
shared):

- ``codec(fast)+tracker``: the production path (struct fast path for the hot
  types, pymavlink for the rest) followed by ``VehicleTracker.ingest``;
- ``codec(pymavlink)+tracker``: the same with every frame decoded by pymavlink;
- ``codec(fast)`` and ``pymavlink parse_buffer``: decode only, for reference;
- ``udp loopback``: the real thing on 127.0.0.1 -- 50 UDP sockets each send
  50 frames/s (2 500 msg/s) for 2 s, paced, to a ``UdpLink`` whose callback
  runs codec + tracker; it reports sent/received/decoded and the CPU share.

``margin_50x50Hz`` is the measured rate over the 2 500 msg/s that 50
vehicles at 50 Hz produce. Run with ``python -m bench.bench_link``.
"""

from __future__ import annotations

import asyncio
import socket
import statistics
import time
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import common as mavlink2

from bench.cli import table_main
from gcs.link.address import parse_address
from gcs.link.codec import MavlinkCodec
from gcs.link.tracker import VehicleTracker
from gcs.link.transport import Datagram, UdpLink

N_VEHICLES = 50
RATE_HZ = 50
REQUIRED_MSG_S = N_VEHICLES * RATE_HZ
T0 = 1_765_700_000.0


def telemetry_stream(
    n_vehicles: int = N_VEHICLES, seconds: int = 2
) -> list[tuple[bytes, tuple[str, int], float]]:
    """(datagram, source address, receive time) of ``n_vehicles`` for ``seconds``, time-ordered."""
    out: list[tuple[bytes, tuple[str, int], float]] = []
    vehicles = [mavlink2.MAVLink(None, srcSystem=s + 1, srcComponent=1) for s in range(n_vehicles)]

    def pack(mav: Any, msg: Any) -> bytes:
        buf = bytes(msg.pack(mav))
        mav.seq = (mav.seq + 1) % 256
        return buf

    for tick in range(seconds * 50):  # 50 Hz ticks
        t = tick / 50
        ms = int(t * 1000) + 1
        for i, mav in enumerate(vehicles):
            addr = ("127.0.0.1", 20000 + i)
            rx = T0 + t + 1e-4 * i
            x = 0.01 * tick + i
            frames = [
                mav.local_position_ned_encode(ms, x, 2.0, -10.0, 0.5, 0.0, 0.0),
                mav.attitude_encode(ms, 0.01, -0.02, 1.0, 0.0, 0.0, 0.1),
            ]
            if tick % 5 == 0:
                frames.append(
                    mav.global_position_int_encode(
                        ms, 473977420 + tick, 85455940, 498000, 10000, 50, 0, 0, 9000
                    )
                )
                frames.append(
                    mav.position_target_local_ned_encode(
                        ms, 1, 0x0DF8, x, 2.0, -10.0, 0, 0, 0, 0, 0, 0, 0, 0
                    )
                )
            if tick % 50 == 0:
                frames.append(mav.heartbeat_encode(2, 12, 129, 6 << 16, 4, 3))
                frames.append(mav.sys_status_encode(7, 7, 7, 200, 12000, 100, 90, 0, 0, 0, 0, 0, 0))
                frames.append(mav.system_time_encode(int((T0 + t) * 1e6), ms))
                frames.append(mav.extended_sys_state_encode(0, 2))
            out += [(pack(mav, f), addr, rx) for f in frames]
    return out


def _rate(run: Callable[[], int], repeats: int) -> tuple[float, int]:
    """Median messages per CPU second of ``run()`` (which returns how many it handled).

    CPU time of this process, not wall time: the machine is shared, and the
    question is what one core can ingest.
    """
    rates = []
    n = 0
    for _ in range(repeats):
        t0 = time.process_time()
        n = run()
        rates.append(n / (time.process_time() - t0))
    return statistics.median(rates), n


def _offline_rows(repeats: int) -> list[dict[str, object]]:
    stream = telemetry_stream()

    def codec_tracker(fast: bool) -> Callable[[], int]:
        def run() -> int:
            codec, tracker = MavlinkCodec(fast_path=fast), VehicleTracker()
            n = 0
            for data, addr, rx in stream:
                for e in codec.decode_datagram(data, rx_time_s=rx, peer=addr).events:
                    tracker.ingest(e)
                    n += 1
            return n

        return run

    def codec_only() -> int:
        codec = MavlinkCodec(fast_path=True)
        return sum(
            len(codec.decode_datagram(d, rx_time_s=rx, peer=a).events) for d, a, rx in stream
        )

    def pymavlink_only() -> int:
        parsers: dict[tuple[str, int], Any] = {}
        n = 0
        for data, addr, _ in stream:
            p = parsers.get(addr)
            if p is None:
                p = parsers[addr] = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
                p.robust_parsing = True
            n += len(p.parse_buffer(data) or ())
        return n

    rows: list[dict[str, object]] = []
    for name, run in (
        ("codec(fast)+tracker", codec_tracker(True)),
        ("codec(pymavlink)+tracker", codec_tracker(False)),
        ("codec(fast)", codec_only),
        ("pymavlink parse_buffer", pymavlink_only),
    ):
        rate, n = _rate(run, repeats)
        if n != len(stream):
            raise RuntimeError(f"{name}: decoded {n} of {len(stream)} messages")
        rows.append(
            {
                "path": name,
                "messages": n,
                "msg_per_s": rate,
                "us_per_msg": 1e6 / rate,
                "margin_50x50Hz": rate / REQUIRED_MSG_S,
            }
        )
    return rows


async def _udp_loopback(seconds: float) -> dict[str, object]:
    codec, tracker = MavlinkCodec(), VehicleTracker()
    counts = {"received": 0, "decoded": 0}

    def on_datagram(dg: Datagram) -> None:
        counts["received"] += 1
        d = codec.decode_datagram(dg.data, rx_time_s=dg.rx_time_s, peer=dg.addr)
        for e in d.events:
            tracker.ingest(e)
        counts["decoded"] += len(d.events)

    link = UdpLink(parse_address("udpin:127.0.0.1:0"), on_datagram=on_datagram)
    await link.start()
    dest = link.local_address
    socks = []
    for _ in range(N_VEHICLES):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        s.setblocking(False)
        socks.append(s)
    vehicles = [mavlink2.MAVLink(None, srcSystem=i + 1, srcComponent=1) for i in range(N_VEHICLES)]
    sent = 0
    loop = asyncio.get_running_loop()
    ticks = int(seconds * RATE_HZ)
    cpu0, wall0 = time.process_time(), time.perf_counter()
    start = loop.time()
    try:
        for tick in range(ticks):
            for mav, s in zip(vehicles, socks, strict=True):
                msg = mav.local_position_ned_encode(tick * 20 + 1, 1.0, 2.0, -3.0, 0, 0, 0)
                buf = bytes(msg.pack(mav))
                mav.seq = (mav.seq + 1) % 256
                s.sendto(buf, dest)
                sent += 1
            await asyncio.sleep(max(0.0, start + (tick + 1) / RATE_HZ - loop.time()))
        deadline = loop.time() + 1.0
        while counts["received"] < sent and loop.time() < deadline:
            await asyncio.sleep(0.01)  # drain what is still in the socket buffer
    finally:
        wall = time.perf_counter() - wall0
        cpu = time.process_time() - cpu0
        link.close()
        for s in socks:
            s.close()
    return {
        "path": f"udp loopback {N_VEHICLES} x {RATE_HZ} Hz, {seconds:g} s (sender in-process)",
        "messages": sent,
        "received": counts["received"],
        "decoded": counts["decoded"],
        "dropped": sent - counts["received"],
        "cpu_share": cpu / wall,
    }


def rows_link(repeats: int = 3, udp_seconds: float = 2.0) -> list[dict[str, object]]:
    """The benchmark rows (see the module docstring)."""
    rows = _offline_rows(repeats)
    if udp_seconds > 0:
        rows.append(asyncio.run(_udp_loopback(udp_seconds)))
    return rows


COLUMNS = [
    "path",
    "messages",
    "msg_per_s",
    "us_per_msg",
    "margin_50x50Hz",
    "received",
    "decoded",
    "dropped",
    "cpu_share",
]


main = table_main(
    rows_link,
    f"MAVLink telemetry ingest, one core (need {REQUIRED_MSG_S} msg/s for "
    f"{N_VEHICLES} vehicles x {RATE_HZ} Hz)",
    COLUMNS,
)
"""Print the table."""


if __name__ == "__main__":
    raise SystemExit(main())

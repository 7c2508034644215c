"""The latency proxy: in-process over real UDP, and ``delaygcs proxy`` in front of the sim."""

from __future__ import annotations

import asyncio
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2

from gcs.link import signing
from tests.helpers.proxy import start_proxy_rig
from tests.helpers.runs import cli_options, local_addr, proxy_args, proxy_stats
from vehicle_sim.latency import DelayConfig

M = mavlink2
LOCALHOST = "127.0.0.1"
pytestmark = pytest.mark.integration


def test_forwards_untouched_with_per_direction_delay_and_loss() -> None:
    async def main() -> dict[str, Any]:
        loop = asyncio.get_running_loop()
        rig = await start_proxy_rig(
            uplink=DelayConfig(delay_ms=80.0),
            downlink=DelayConfig(delay_ms=30.0, loss_pct=50),
            seed=1,
        )
        vehicle, gcs = rig.vehicle, rig.gcs
        rng = np.random.default_rng(2)
        payloads = [rng.bytes(int(rng.integers(1, 1400))) for _ in range(20)]
        sent_up: dict[bytes, float] = {}
        sent_down: dict[bytes, float] = {}
        for p in payloads:  # GCS -> proxy gcs side -> vehicle (uplink)
            sent_up[p] = loop.time()
            gcs.send(p, rig.gcs_side)
            await asyncio.sleep(0.002)
        down = [rng.bytes(64) for _ in range(200)]
        for p in down:  # vehicle -> proxy listen -> GCS (downlink)
            sent_down[p] = loop.time()
            vehicle.send(p, rig.listen)
            await asyncio.sleep(0.002)
        await asyncio.sleep(0.3)
        report = rig.proxy.report()
        rig.close()
        up_lat = [t - sent_up[d] for t, d, _ in vehicle.got]
        down_lat = [t - sent_down[d] for t, d, _ in gcs.got]
        return {
            "report": report,
            "payloads": payloads,
            "vehicle_got": vehicle.received(),
            "up_lat": up_lat,
            "down_lat": down_lat,
            "n_down": len(gcs.got),
            "from": {a for _, _, a in vehicle.got},
            "listen": rig.listen,
        }

    r = asyncio.run(main())
    assert r["vehicle_got"] == r["payloads"]  # byte for byte, in order
    assert all(0.0799 <= x <= 0.11 for x in r["up_lat"]), r["up_lat"]
    # one loop runs both ends and the proxy: allow it some scheduling lag, never earliness
    assert all(0.0299 <= x <= 0.06 for x in r["down_lat"]), sorted(r["down_lat"])[-10:]
    assert np.median(r["down_lat"]) < 0.04
    # uplink leaves through the listen socket, so the vehicle sees its "GCS" address
    assert r["from"] == {tuple(r["listen"])}
    n = 200
    assert abs(r["n_down"] - n / 2) <= 4 * np.sqrt(n / 4)
    rep = r["report"]
    assert rep["up_in"] == rep["up_out"] == 20
    assert rep["down_in"] == n and rep["downlink"]["dropped"] == n - r["n_down"]


def test_delaygcs_proxy_in_front_of_the_simulator(
    start_sim: Callable[..., Any],
    start_proxy: Callable[..., Any],
    mav_peer: Callable[..., Any],
    udp_port: Callable[[], int],
) -> None:
    peer = mav_peer()
    listen, vehicle_port, gcs_side = udp_port(), udp_port(), udp_port()
    proxy = start_proxy(
        *proxy_args(listen, peer.port, vehicle_port, gcs_side, uplink_ms=120, downlink_ms=70)
    )
    start_sim(*cli_options(port=vehicle_port, gcs=local_addr(listen)))
    peer.target = (LOCALHOST, gcs_side)
    got = peer.wait_for("HEARTBEAT", 10.0)
    assert got is not None and got[1].get_srcSystem() == 1
    rtts = []
    for _ in range(5):
        ts1 = time.monotonic_ns()
        peer.send(M.MAVLink_timesync_message(0, ts1))
        r = peer.wait_for("TIMESYNC", 2.0, cond=lambda m, ts1=ts1: m.ts1 == ts1)
        assert r is not None
        rtts.append((time.monotonic_ns() - ts1) / 1e6)
    assert np.median(rtts) == pytest.approx(190.0, abs=10.0), rtts
    assert min(rtts) >= 189.0
    stats = proxy_stats(proxy)
    assert stats["up_in"] >= 5 and stats["down_in"] > 10


def test_signed_frames_pass_byte_identical_and_are_audited() -> None:
    key = signing.key_from_passphrase("proxy-audit")

    def frames(mav_key: bytes | None, n: int, sysid: int) -> list[bytes]:
        mav = M.MAVLink(None, srcSystem=sysid, srcComponent=1)
        signing.configure_outgoing(mav, mav_key, now_unix_s=time.time())
        return [bytes(M.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(mav)) for _ in range(n)]

    async def main() -> dict[str, Any]:
        rig = await start_proxy_rig(
            uplink=DelayConfig(delay_ms=10.0), downlink=DelayConfig(delay_ms=10.0), signing_key=key
        )
        up = frames(key, 5, 255) + frames(None, 2, 254) + frames(b"\x01" * 32, 3, 253)
        down = frames(key, 8, 1)
        down.append(b"".join(frames(key, 2, 2)))  # two frames in one datagram
        down.append(down[0])  # a replay is forwarded as well, and reported
        for d in up:
            rig.gcs.send(d, rig.gcs_side)
        for d in down:
            rig.vehicle.send(d, rig.listen)
        await asyncio.sleep(0.2)
        report = rig.proxy.report()
        rig.close()
        return {
            "up": up,
            "down": down,
            "report": report,
            "vehicle_got": rig.vehicle.received(),
            "gcs_got": rig.gcs.received(),
        }

    r = asyncio.run(main())
    assert r["vehicle_got"] == r["up"] and r["gcs_got"] == r["down"]  # not re-signed
    audit = r["report"]["signing"]
    assert audit["key_id"] == signing.key_id(key)
    assert audit["uplink"] == {"signed_ok": 5, "unsigned": 2, "bad_signature": 3}
    assert audit["downlink"] == {"signed_ok": 10, "replay": 1}

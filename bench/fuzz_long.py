"""Seeded-mutation fuzzing of the GCS codec + tracker and the simulator's endpoint.

The generators here are shared by the suite (``tests/fuzz/``, ~10^4 datagrams)
and by the long run behind ``make fuzz`` (``python -m bench.fuzz_long``,
10^6 datagrams and more). Inputs, all from one ``np.random.Generator``:

* valid frames of every telemetry type the GCS decodes, MAVLink 1 and 2 mixed,
  from several system ids, including the impossible ones (0, and 255: the
  GCS's own id, spoofed);
* valid frames carrying absurd values: NaN/inf positions, velocities and
  attitudes, latitudes out of range, timestamps going backwards or jumping to
  the far future (``time_boot_ms = 2^32 - 1``);
* mutations of those: 1-3 bit flips, truncation, wrong CRC, junk before or
  after, overwritten length byte, random bytes, oversized datagrams (up to
  the 65 507-byte UDP payload limit).

The invariant checked per datagram is the h11 one (gcs/link/codec.py): nothing raises,
and every byte is accounted for -- ``nbytes_accepted + sum(rejection.nbytes) ==
len(datagram)`` and at least one event or rejection per datagram -- and per
run ``frames_ok + rejected_total`` of the codec's counters equals the events
plus rejections handed out. Tracker state stays finite.
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Callable
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

UDP_MAX_PAYLOAD = 65_507
"""Largest UDP payload over IPv4, bytes (65 535 - 8 UDP - 20 IP header)."""

NAN = float("nan")
INF = float("inf")
ABSURD_FLOATS = (NAN, INF, -INF, 3.4e38, -3.4e38)
"""Float values no real vehicle reports (float32 max is still finite: it must pass)."""

TIME_FAR_FUTURE_MS = 0xFFFFFFFF
"""``time_boot_ms`` at its uint32 maximum (49.7 days after boot)."""

GCS_SYSID = 255
SENDER_SYSIDS = (1, 2, 3, 0, GCS_SYSID)
"""System ids frames are packed with: real vehicles, then sysid 0 and our own id spoofed."""

_ENC = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)  # only for *_encode helpers


def _vehicle_messages(rng: np.random.Generator, t_ms: int) -> list[Callable[[], Any]]:
    """Makers of one message of every telemetry type the GCS decodes, stamped ``t_ms``."""
    p = rng.uniform(-50.0, 50.0, size=3)
    v = rng.uniform(-5.0, 5.0, size=3)
    e = _ENC
    return [
        lambda: e.heartbeat_encode(2, 12, 1 | 128, 6 << 16, 4, 3),
        lambda: e.local_position_ned_encode(t_ms, p[0], p[1], p[2], v[0], v[1], v[2]),
        lambda: e.attitude_encode(t_ms, 0.1, -0.1, 1.0, 0.01, 0.02, 0.03),
        lambda: e.global_position_int_encode(
            t_ms, 473_977_420, 85_455_940, 500_000, 10_000, 0, 0, 0, 0
        ),
        lambda: e.system_time_encode(1_765_000_000_000_000 + 1000 * t_ms, t_ms),
        lambda: e.timesync_encode(0, 123_456_789),
        lambda: e.sys_status_encode(0, 0, 0, 500, 12_000, 500, 80, 0, 0, 0, 0, 0, 0),
        lambda: e.extended_sys_state_encode(0, 2),
        lambda: e.position_target_local_ned_encode(
            t_ms, 1, 0b110111111000, p[0], p[1], p[2], 0, 0, 0, 0, 0, 0, 0, 0
        ),
        lambda: e.command_ack_encode(400, 0),
        lambda: e.statustext_encode(6, b"fuzz"),
        lambda: e.vfr_hud_encode(1.0, 1.0, 90, 50, 10.0, 0.0),
    ]


def _absurd_messages(rng: np.random.Generator, t_ms: int) -> list[Callable[[], Any]]:
    """Well-formed frames whose values are absurd (NaN/inf, out of range, clock jumps)."""
    bad = float(rng.choice(ABSURD_FLOATS))
    i = int(rng.integers(3))
    p = [1.0, 2.0, -10.0]
    p[i] = bad
    e = _ENC
    return [
        lambda: e.local_position_ned_encode(t_ms, p[0], p[1], p[2], 0.0, 0.0, 0.0),
        lambda: e.local_position_ned_encode(t_ms, 1.0, 2.0, -10.0, bad, 0.0, 0.0),
        lambda: e.attitude_encode(t_ms, bad, 0.0, 0.0, 0.0, 0.0, 0.0),
        lambda: e.global_position_int_encode(
            t_ms, 1_000_000_000, 0, 0, 0, 0, 0, 0, 0
        ),  # lat 100 deg
        lambda: e.local_position_ned_encode(TIME_FAR_FUTURE_MS, 5.0, 5.0, -5.0, 0, 0, 0),
        lambda: e.local_position_ned_encode(
            max(t_ms - int(rng.integers(1, 5000)), 0), 7, 7, -7, 0, 0, 0
        ),
        lambda: e.position_target_local_ned_encode(t_ms, 1, 0, bad, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0),
    ]


class FrameSource:
    """Packs messages into frames from several senders, with their own sequence numbers.

    Parameters
    ----------
    sysids : tuple of int
        System ids to pack with (0 and 255 included by default: both must be rejected).
    """

    def __init__(self, sysids: tuple[int, ...] = SENDER_SYSIDS) -> None:
        self._mavs = {s: mavlink2.MAVLink(None, srcSystem=s, srcComponent=1) for s in sysids}
        self.sysids = sysids

    def pack(self, msg: Any, sysid: int, *, v1: bool) -> bytes:
        """Frame ``msg`` as ``sysid`` (MAVLink 1 if ``v1`` and the id fits in a byte)."""
        mav = self._mavs[sysid]
        buf = bytes(msg.pack(mav, force_mavlink1=v1 and msg.id < 256))
        mav.seq = (mav.seq + 1) % 256
        return buf

    def frame(self, rng: np.random.Generator, t_ms: int, *, absurd_p: float = 0.2) -> bytes:
        """One random valid (possibly absurd-valued) frame, v1 or v2, from a random sender."""
        make = _absurd_messages if rng.random() < absurd_p else _vehicle_messages
        msgs = make(rng, t_ms)
        msg = msgs[int(rng.integers(len(msgs)))]()
        sysid = self.sysids[int(rng.integers(len(self.sysids)))]
        return self.pack(msg, sysid, v1=bool(rng.random() < 0.3))


def mutate(rng: np.random.Generator, data: bytes) -> bytes:
    """One random corruption of ``data`` (see the module docstring); may return it unchanged."""
    kind = int(rng.integers(9))
    b = bytearray(data)
    if kind == 0 and b:  # flip 1-3 bits
        for _ in range(int(rng.integers(1, 4))):
            i = int(rng.integers(len(b)))
            b[i] ^= 1 << int(rng.integers(8))
    elif kind == 1:  # truncate
        b = b[: int(rng.integers(len(b) + 1))]
    elif kind == 2 and b:  # wrong CRC
        b[-1 - int(rng.integers(2))] ^= int(rng.integers(1, 256))
    elif kind == 3:  # junk before or after
        junk = rng.bytes(int(rng.integers(1, 24)))
        b = bytearray(junk) + b if rng.random() < 0.5 else b + bytearray(junk)
    elif kind == 4:  # random bytes
        b = bytearray(rng.bytes(int(rng.integers(0, 300))))
    elif kind == 5 and len(b) > 1:  # overwrite the length byte
        b[1] = int(rng.integers(256))
    elif kind == 6 and len(b) > 2:  # flip the v1/v2 magic, or set unknown incompat flags
        if rng.random() < 0.5:
            b[0] = 0xFE if b[0] == 0xFD else 0xFD
        else:
            b[2] = int(rng.integers(256))
    # kind 7, 8: unchanged (valid frames must keep flowing through the fuzz)
    return bytes(b)


def datagram(rng: np.random.Generator, source: FrameSource, t_ms: int) -> bytes:
    """One fuzzed datagram: 1-3 frames, each maybe mutated; rarely oversized."""
    r = rng.random()
    if r < 0.0005:  # oversized: a full UDP payload of frames and junk
        parts: list[bytes] = []
        size = 0
        while size < UDP_MAX_PAYLOAD - 300:
            f = source.frame(rng, t_ms)
            parts.append(f)
            size += len(f)
        return b"".join(parts)[:UDP_MAX_PAYLOAD]
    if r < 0.001:
        return rng.bytes(int(rng.integers(300, UDP_MAX_PAYLOAD + 1)))
    n = int(rng.integers(1, 4))
    return b"".join(mutate(rng, source.frame(rng, t_ms)) for _ in range(n))


# ---------------------------------------------------------------------------- runs
def fuzz_gcs(
    n_datagrams: int, rng: np.random.Generator, *, check: Callable[[bool, str], None] | None = None
) -> dict[str, Any]:
    """Feed ``n_datagrams`` to one codec and tracker; return the counts.

    ``check(condition, message)`` is called for every invariant (default:
    raise ``AssertionError``). Returns ``sent``, ``events``, ``rejected``,
    ``rejected_by_reason``, ``frames_ok`` and ``rejected_total`` (the codec's
    own counters), ``tracker_vehicles``.
    """
    from gcs.link.codec import MavlinkCodec
    from gcs.link.tracker import VehicleTracker

    def _assert(ok: bool, msg: str) -> None:
        if not ok:
            raise AssertionError(msg)

    chk = check if check is not None else _assert
    codec = MavlinkCodec()
    tracker = VehicleTracker()
    source = FrameSource()
    peer = ("127.0.0.1", 14_551)
    n_events = n_rej = 0
    t_ms = 1_000
    for i in range(n_datagrams):
        t_ms += 10
        data = datagram(rng, source, t_ms)
        d = codec.decode_datagram(data, rx_time_s=1_765_000_000.0 + 0.01 * i, peer=peer)
        chk(d.nbytes_in == len(data), "nbytes_in")
        chk(d.nbytes_accepted + sum(r.nbytes for r in d.rejections) == len(data), "bytes lost")
        chk(len(d.events) + len(d.rejections) >= 1, "datagram neither parsed nor rejected")
        for r in d.rejections:
            chk(bool(r.reason), "rejection without a reason")
        for e in d.events:
            chk(1 <= e.sysid <= 254, f"impossible sysid {e.sysid} accepted")
            tracker.ingest(e)
        n_events += len(d.events)
        n_rej += len(d.rejections)
    stats = codec.peer_stats(peer)
    now = 1_765_000_000.0 + 0.01 * n_datagrams
    for snap in tracker.snapshots(now):
        for name in ("pos_ned_m", "vel_ned_m_s", "rpy_rad"):
            v = getattr(snap, name)
            chk(v is None or bool(np.all(np.isfinite(v))), f"non-finite {name} in the tracker")
    return {
        "sent": n_datagrams,
        "events": n_events,
        "rejected": n_rej,
        "datagrams_counted": stats.datagrams,
        "frames_ok": stats.frames_ok,
        "rejected_total": stats.rejected_total,
        "rejected_by_reason": dict(sorted(stats.rejected.items())),
        "tracker_vehicles": len(tracker.sysids()),
    }


def uplink_messages(rng: np.random.Generator) -> list[Callable[[], Any]]:
    """Makers of what a GCS sends a vehicle, plausible and absurd (NaN setpoints and params)."""
    bad = float(rng.choice(ABSURD_FLOATS))
    p = rng.uniform(-20.0, 20.0, size=3)
    e = _ENC
    return [
        lambda: e.heartbeat_encode(6, 8, 0, 0, 0, 3),
        lambda: e.set_position_target_local_ned_encode(
            0, 1, 1, 1, 0b110111111000, p[0], p[1], p[2], 0, 0, 0, 0, 0, 0, 0, 0
        ),
        lambda: e.set_position_target_local_ned_encode(
            0, 1, 1, 1, 0b110111111000, bad, p[1], p[2], 0, 0, 0, 0, 0, 0, 0, 0
        ),
        lambda: e.set_position_target_local_ned_encode(
            0, 1, 1, 1, 0b110111000111, 0, 0, 0, bad, 0, 0, 0, 0, 0, 0, 0
        ),
        lambda: e.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0),  # arm
        lambda: e.command_long_encode(1, 1, 22, 0, 0, 0, 0, 0, 0, 0, bad),  # takeoff, absurd alt
        lambda: e.command_long_encode(1, 1, 511, 0, 33, bad, 0, 0, 0, 0, 0),  # message interval
        lambda: e.command_long_encode(1, 1, 176, 0, 1, 4, bad, 0, 0, 0, 0),  # set mode
        lambda: e.command_int_encode(1, 1, 6, 192, 0, 0, bad, 0, 0, bad, 0, 0, bad),  # reposition
        lambda: e.set_mode_encode(1, 1, 4 << 16),
        lambda: e.param_request_list_encode(1, 1),
        lambda: e.param_request_read_encode(1, 1, b"SIM_LAT_UP_MS", -1),
        lambda: e.param_set_encode(1, 1, b"SIM_LAT_UP_MS", bad, 9),
        lambda: e.timesync_encode(0, 987_654_321),
        lambda: e.ping_encode(1, 2, 0, 0),
        lambda: e.command_long_encode(7, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0),  # for another vehicle
    ]


def fuzz_endpoint(
    n_datagrams: int,
    rng: np.random.Generator,
    *,
    check: Callable[[bool, str], None] | None = None,
    physics_every: int = 50,
) -> dict[str, Any]:
    """Feed ``n_datagrams`` uplink datagrams to a simulated vehicle's endpoint.

    Invariants: ``receive`` never raises, every non-empty
    datagram moves at least one outcome counter, the vehicle's state stays
    finite while its physics runs (4 physics ticks every ``physics_every``
    datagrams). Returns ``sent`` and the endpoint's counters (a handler that
    raised is caught by the endpoint and counted as ``handler_error``).
    """
    from vehicle_sim.airframe import Airframe
    from vehicle_sim.autopilot import Autopilot, AutopilotConfig
    from vehicle_sim.endpoint import EndpointConfig, VehicleEndpoint
    from vehicle_sim.params import ParamStore

    def _assert(ok: bool, msg: str) -> None:
        if not ok:
            raise AssertionError(msg)

    chk = check if check is not None else _assert
    ap = Autopilot(
        AutopilotConfig(role="controlled", setpoint_timeout_s=1.0),
        Airframe(),
        np.array([0.0, 0.0, 0.0]),
        np.random.default_rng(0),
    )
    ep = VehicleEndpoint(
        config=EndpointConfig(sysid=1),
        autopilot=ap,
        params=ParamStore(None),
        rng=np.random.default_rng(1),
    )
    source = FrameSource(sysids=(255, 254, 0, 1))  # GCSs, sysid 0, the vehicle's own id spoofed
    t_unix = 1_765_000_000.0
    for i in range(n_datagrams):
        msgs = uplink_messages(rng)
        parts = []
        for _ in range(int(rng.integers(1, 4))):
            sysid = source.sysids[int(rng.integers(len(source.sysids)))]
            frame = source.pack(msgs[int(rng.integers(len(msgs)))](), sysid, v1=rng.random() < 0.3)
            parts.append(mutate(rng, frame))
        data = b"".join(parts)
        if rng.random() < 0.002:
            data = rng.bytes(int(rng.integers(300, UDP_MAX_PAYLOAD + 1)))
        before = sum(v for k, v in ep.counters.items() if k != "datagrams")
        ep.receive(data, t_unix + 0.01 * i)
        after = sum(v for k, v in ep.counters.items() if k != "datagrams")
        chk(not data or after > before, "a non-empty datagram left no count")
        if i % physics_every == 0:
            for _ in range(4):
                ap.step()
            chk(bool(np.all(np.isfinite(ap.body.pos_ned_m))), "vehicle position not finite")
    chk(ep.counters["datagrams"] == n_datagrams, "datagrams not all counted")
    return {"sent": n_datagrams, "counters": dict(sorted(ep.counters.items()))}


def main(argv: list[str] | None = None) -> int:
    """``python -m bench.fuzz_long [--datagrams N] [--endpoint-datagrams M] [--seed S]``."""
    import logging

    from gcs import console

    logging.getLogger("vehicle_sim").setLevel(logging.ERROR)  # handler errors are counted
    parser = argparse.ArgumentParser(prog="python -m bench.fuzz_long", description=__doc__)
    parser.add_argument("--datagrams", type=int, default=1_000_000)
    parser.add_argument("--endpoint-datagrams", type=int, default=200_000)
    parser.add_argument("--seed", type=int, default=20261214)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    rows = []
    t0 = time.perf_counter()
    gcs_counts = fuzz_gcs(args.datagrams, np.random.default_rng(args.seed))
    t1 = time.perf_counter()
    ep_counts = fuzz_endpoint(args.endpoint_datagrams, np.random.default_rng(args.seed + 1))
    t2 = time.perf_counter()
    ok_gcs = (
        gcs_counts["frames_ok"] + gcs_counts["rejected_total"]
        == gcs_counts["events"] + gcs_counts["rejected"]
        and gcs_counts["datagrams_counted"] == gcs_counts["sent"]
    )
    rows.append(
        {
            "target": "gcs codec+tracker",
            "datagrams": gcs_counts["sent"],
            "events": gcs_counts["events"],
            "rejected": gcs_counts["rejected"],
            "accounted": ok_gcs,
            "seconds": round(t1 - t0, 1),
            "datagrams_per_s": round(gcs_counts["sent"] / max(t1 - t0, 1e-9)),
        }
    )
    rows.append(
        {
            "target": "sim endpoint",
            "datagrams": ep_counts["sent"],
            "events": sum(v for k, v in ep_counts["counters"].items() if k.startswith("rx:")),
            "rejected": sum(
                v
                for k, v in ep_counts["counters"].items()
                if not k.startswith("rx:") and k != "datagrams"
            ),
            "accounted": True,
            "seconds": round(t2 - t1, 1),
            "datagrams_per_s": round(ep_counts["sent"] / max(t2 - t1, 1e-9)),
        }
    )
    if args.json:
        console.emit_json(
            {
                "rows": rows,
                "gcs_rejected_by_reason": gcs_counts["rejected_by_reason"],
                "endpoint_counters": ep_counts["counters"],
            }
        )
    else:
        console.emit_table(rows, title="fuzz (seeded mutation): no crash, every datagram counted")
        console.emit_table([gcs_counts["rejected_by_reason"]], title="GCS rejections by reason")
    return 0 if ok_gcs and math.isfinite(t2) else 1


if __name__ == "__main__":
    raise SystemExit(main())

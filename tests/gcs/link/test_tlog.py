"""Tests of gcs/link/tlog.py: records read back by pymavlink with their times and directions."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink2

from gcs.link.codec import MavlinkCodec
from gcs.link.tlog import TlogWriter
from tests.helpers.link import pack_next

T0 = 1_765_700_000.0


def _vehicle_frames(n: int) -> list[bytes]:
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    out = []
    for k in range(n):
        msg = mav.local_position_ned_encode(k * 100, 1.0 * k, 2.0, -3.0, 0.0, 0.0, 0.0)
        out.append(pack_next(mav, msg))
    return out


def _read_all(path: Path) -> list[Any]:
    conn = mavutil.mavlink_connection(str(path))
    msgs = []
    try:
        while (m := conn.recv_match()) is not None:
            msgs.append(m)
    finally:
        conn.close()
    return msgs


def test_records_read_back_by_pymavlink_with_times_and_both_directions(tmp_path: Path) -> None:
    path = tmp_path / "mission" / "traffic.tlog"
    codec = MavlinkCodec()
    incoming = _vehicle_frames(3)
    expected: list[tuple[str, int, float]] = []
    with TlogWriter(path) as tlog:
        assert tlog.write(codec.heartbeat(), T0 + 0.000_001) == 1
        expected.append(("HEARTBEAT", 255, T0 + 0.000_001))
        assert tlog.write(incoming[0], T0 + 0.25) == 1
        expected.append(("LOCAL_POSITION_NED", 1, T0 + 0.25))
        # one datagram with two frames and some garbage: two records, garbage skipped
        assert tlog.write(b"\x00\x01" + incoming[1] + incoming[2] + b"\xfd\x10", T0 + 0.5) == 2
        expected += [("LOCAL_POSITION_NED", 1, T0 + 0.5)] * 2
        data, _ = codec.timesync_request(T0 + 0.75)
        tlog.write(data, T0 + 0.75)
        expected.append(("TIMESYNC", 255, T0 + 0.75))
        assert tlog.records == 5 and tlog.skipped_bytes == 4
    assert tlog.closed
    msgs = _read_all(path)
    got = [(m.get_type(), m.get_srcSystem(), m._timestamp) for m in msgs]
    assert [g[:2] for g in got] == [e[:2] for e in expected]
    for g, e in zip(got, expected, strict=True):
        assert g[2] == pytest.approx(e[2], abs=1e-6)
    assert [m.x for m in msgs if m.get_type() == "LOCAL_POSITION_NED"] == [0.0, 1.0, 2.0]


def test_record_layout_is_timestamp_then_frame(tmp_path: Path) -> None:
    path = tmp_path / "x.tlog"
    frame = _vehicle_frames(1)[0]
    with TlogWriter(path) as tlog:
        tlog.write(frame, 1.5)
    raw = path.read_bytes()
    assert raw == (1_500_000).to_bytes(8, "big") + frame


def test_appends_and_flushes_each_write(tmp_path: Path) -> None:
    path = tmp_path / "x.tlog"
    frames = _vehicle_frames(2)
    first = TlogWriter(path)
    first.write(frames[0], T0)
    assert path.stat().st_size == 8 + len(frames[0])  # flushed without closing
    first.close()
    with TlogWriter(path) as second:
        second.write(frames[1], T0 + 1)
    assert len(_read_all(path)) == 2


def test_rejects_bad_use(tmp_path: Path) -> None:
    tlog = TlogWriter(tmp_path / "x.tlog")
    with pytest.raises(ValueError, match="Unix time"):
        tlog.write(_vehicle_frames(1)[0], float("nan"))
    tlog.close()
    tlog.close()
    with pytest.raises(ValueError, match="closed"):
        tlog.write(b"", T0)

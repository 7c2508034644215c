"""Tests of gcs/link/adsb.py: ADSB_VEHICLE -> LOCAL_NED tracks, validity, age, stale sets."""

from __future__ import annotations

import math
from itertools import pairwise
from typing import Any

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2

from gcs.core.disturbance import sound_acceleration_disturbance
from gcs.core.models import double_integrator3
from gcs.core.prediction import DelayedStatePredictor
from gcs.geo import Home
from gcs.link import adsb
from gcs.link.codec import MavlinkCodec
from gcs.link.events import AdsbVehicle

M = mavlink2
PEER = ("127.0.0.1", 14555)
R_EARTH = 6_371_008.8  # mean Earth radius, m (IUGG), written out for the hand computation
HOME = Home(lat_deg=47.397742, lon_deg=8.545594, alt_m=488.0)
ALL_VALID = (
    adsb.FLAG_COORDS
    | adsb.FLAG_ALTITUDE
    | adsb.FLAG_HEADING
    | adsb.FLAG_VELOCITY
    | adsb.FLAG_VERTICAL_VELOCITY
    | adsb.FLAG_CALLSIGN
)


def _decode(msg: Any, *, rx: float = 1000.0, sysid: int = 1) -> AdsbVehicle:
    """Pack ``msg`` as vehicle ``sysid`` would and decode it with the real codec."""
    mav = M.MAVLink(None, srcSystem=sysid, srcComponent=1)
    data = bytes(msg.pack(mav))
    out = MavlinkCodec().decode_datagram(data, rx_time_s=rx, peer=PEER)
    assert not out.rejections and len(out.events) == 1
    ev = out.events[0]
    assert isinstance(ev, AdsbVehicle)
    return ev


def _msg(
    *,
    lat_e7: int = 473977420,
    lon_e7: int = 85455940,
    alt_mm: int = 500_000,
    heading_cdeg: int = 0,
    hor_cm_s: int = 0,
    ver_cm_s: int = 0,
    tslc: int = 0,
    flags: int = ALL_VALID,
    icao: int = 0xABC123,
    altitude_type: int = adsb.ALTITUDE_QNH,
) -> Any:
    """An ADSB_VEHICLE message; by default from above home (12 m), still, all flags valid."""
    return M.MAVLink_adsb_vehicle_message(
        icao,
        lat_e7,
        lon_e7,
        altitude_type,
        alt_mm,
        heading_cdeg,
        hor_cm_s,
        ver_cm_s,
        b"TEST1",
        M.ADSB_EMITTER_TYPE_UAV,
        tslc,
        flags,
        0,
    )


def test_hand_computed_case_lat_lon_to_ned_within_0_1_m() -> None:
    # the aircraft 150 m north, 80 m west of home and 35 m above it, by first principles on a
    # sphere: dlat = n / R, dlon = e / (R cos lat0) (radians), then to degE7 as a sender would
    n_true, e_true, d_true = 150.0, -80.0, -35.0
    lat0 = math.radians(HOME.lat_deg)
    lat = HOME.lat_deg + math.degrees(n_true / R_EARTH)
    lon = HOME.lon_deg + math.degrees(e_true / (R_EARTH * math.cos(lat0)))
    ev = _decode(
        _msg(
            lat_e7=round(lat * 1e7),
            lon_e7=round(lon * 1e7),
            alt_mm=round((HOME.alt_m - d_true) * 1e3),
        )
    )
    track = adsb.decode_track(ev, HOME)
    np.testing.assert_allclose(track.pos_ned_m, [n_true, e_true, d_true], atol=0.1)
    # and the other way: north = dlat R, east = dlon R cos(lat0) from the received integers
    dlat = math.radians(ev.lat_deg - HOME.lat_deg)
    dlon = math.radians(ev.lon_deg - HOME.lon_deg)
    hand = [dlat * R_EARTH, dlon * R_EARTH * math.cos(lat0), HOME.alt_m - ev.altitude_m]
    np.testing.assert_allclose(track.pos_ned_m, hand, atol=1e-6)


def test_home_local_offset_and_geometric_altitude() -> None:
    ev = _decode(
        _msg(
            lat_e7=round(HOME.lat_deg * 1e7),
            lon_e7=round(HOME.lon_deg * 1e7),
            alt_mm=548_000,
            altitude_type=adsb.ALTITUDE_GEOMETRIC,
        )
    )
    track = adsb.decode_track(
        ev, HOME, home_local_ned_m=np.array([1.0, 2.0, 0.5]), geoid_undulation_m=48.0
    )
    # ellipsoid height 548 m - undulation 48 m = 500 m AMSL, 12 m above home
    np.testing.assert_allclose(track.pos_ned_m, [1.0, 2.0, 0.5 - 12.0], atol=1e-6)


@pytest.mark.parametrize(
    ("heading_cdeg", "hor_cm_s", "ver_cm_s", "vel_ned"),
    [
        (0, 400, 0, (4.0, 0.0, 0.0)),
        (9000, 250, 100, (0.0, 2.5, -1.0)),
        (18000, 100, -50, (-1.0, 0.0, 0.5)),
        (27000, 300, 0, (0.0, -3.0, 0.0)),
        (4500, 1000, 0, (10 / math.sqrt(2), 10 / math.sqrt(2), 0.0)),
    ],
)
def test_velocity_from_heading_ground_speed_and_climb(
    heading_cdeg: int, hor_cm_s: int, ver_cm_s: int, vel_ned: tuple[float, float, float]
) -> None:
    ev = _decode(_msg(heading_cdeg=heading_cdeg, hor_cm_s=hor_cm_s, ver_cm_s=ver_cm_s))
    track = adsb.decode_track(ev, HOME)
    assert track.vel_ned_m_s is not None
    np.testing.assert_allclose(track.vel_ned_m_s, vel_ned, atol=1e-9)


@pytest.mark.parametrize(
    ("flags", "reason"),
    [
        (ALL_VALID & ~adsb.FLAG_COORDS, "no_coords"),
        (ALL_VALID & ~adsb.FLAG_ALTITUDE, "no_altitude"),
        (0, "no_coords"),
    ],
)
def test_invalid_position_is_rejected_with_reason(flags: int, reason: str) -> None:
    ev = _decode(_msg(flags=flags))
    with pytest.raises(adsb.AdsbRejected) as info:
        adsb.decode_track(ev, HOME)
    assert info.value.reason == reason
    table = adsb.AdsbTable()
    assert table.ingest(ev, HOME) is None
    assert table.counters[reason] == 1 and table.tracks(1000.0) == ()


@pytest.mark.parametrize(
    ("flags", "has_velocity"),
    [
        (ALL_VALID, True),
        (ALL_VALID & ~adsb.FLAG_HEADING, False),
        (ALL_VALID & ~adsb.FLAG_VELOCITY & ~adsb.FLAG_VERTICAL_VELOCITY, False),
        (ALL_VALID & ~adsb.FLAG_VERTICAL_VELOCITY, True),  # older senders: VALID_VELOCITY only
    ],
)
def test_velocity_used_only_when_flags_vouch_for_it(flags: int, has_velocity: bool) -> None:
    ev = _decode(_msg(heading_cdeg=9000, hor_cm_s=300, flags=flags))
    track = adsb.decode_track(ev, HOME)
    assert (track.vel_ned_m_s is not None) is has_velocity
    assert (track.state() is not None) is has_velocity
    state = track.state()
    if has_velocity:
        assert state is not None and state.shape == (6,)
        assert state[3:] == pytest.approx(track.vel_ned_m_s)
    assert (track.callsign == "TEST1") is bool(flags & adsb.FLAG_CALLSIGN)


def test_age_from_tslc_and_downlink_delay() -> None:
    ev = _decode(_msg(tslc=5), rx=2000.0)
    track = adsb.decode_track(ev, HOME, downlink_delay_s=0.25)
    assert track.age_at_rx_s == pytest.approx(5.25)
    assert track.t_meas_s == pytest.approx(2000.0 - 5.25)
    assert track.age_s(2001.0) == pytest.approx(6.25)
    assert adsb.steps_for_age(track.age_s(2001.0), 0.1) == 63


@pytest.mark.parametrize(("age_s", "steps"), [(0.0, 0), (0.1, 1), (0.35, 4), (2.0, 20)])
def test_steps_for_age_is_ceil(age_s: float, steps: int) -> None:
    assert adsb.steps_for_age(age_s, 0.1) == steps


def test_stale_traffic_gives_larger_predicted_sets() -> None:
    # one aircraft, its report predicted to the same instant from growing tslc: the
    # delayed-state set (Alg. 1) spans n = ceil(age / dt) steps, so it grows with the age
    dt = 0.1
    a, _ = double_integrator3(dt)
    w = sound_acceleration_disturbance(np.diag([4.0, 4.0, 1.0]), dt)
    pred = DelayedStatePredictor(a, None, w)
    dirs = np.vstack([np.eye(6)[:3], -np.eye(6)[:3]])
    volumes, widths = [], []
    for tslc in (0, 1, 2, 5):
        ev = _decode(_msg(heading_cdeg=9000, hor_cm_s=300, tslc=tslc), rx=100.0)
        track = adsb.decode_track(ev, HOME, downlink_delay_s=0.1)
        x = track.state()
        assert x is not None
        n = adsb.steps_for_age(track.age_s(100.2), dt)
        pos_set = pred.predict(x, n)[-1].project([0, 1, 2])
        volumes.append(pos_set.volume())
        support = np.array([pred.support(x, n, d) for d in dirs])
        widths.append(float(support[:3].sum() + support[3:].sum()))  # sum of the box widths
    assert all(b > 1.5 * a_ for a_, b in pairwise(volumes)), volumes
    assert all(b > a_ for a_, b in pairwise(widths)), widths


def test_table_keeps_the_newest_report_per_icao_and_expires_old_ones() -> None:
    table = adsb.AdsbTable(adsb.AdsbConfig(max_age_s=3.0, ignore_icao=frozenset({0x111111})))
    t1 = table.ingest(_decode(_msg(tslc=0, icao=0xA1), rx=10.0), HOME)
    assert t1 is not None
    # received later but older (tslc 2): not newer than what we have
    assert table.ingest(_decode(_msg(tslc=2, icao=0xA1), rx=11.0), HOME) is None
    t3 = table.ingest(_decode(_msg(tslc=0, icao=0xA1), rx=11.5), HOME)
    assert t3 is not None and t3.t_meas_s == 11.5
    assert table.ingest(_decode(_msg(icao=0xA2), rx=9.0), HOME) is not None
    assert table.ingest(_decode(_msg(icao=0x111111), rx=11.0), HOME) is None
    assert [t.icao_address for t in table.tracks(11.6)] == [0xA1, 0xA2]
    assert [t.icao_address for t in table.tracks(12.5)] == [0xA1]  # 0xA2 is 3.5 s old
    assert table.counters == {"accepted": 3, "older": 1, "ignored": 1, "expired": 1}


@pytest.mark.parametrize("icao", [0, 1, 0xABC123, adsb.ICAO_MAX])
def test_intruder_keys_never_collide_with_sysids(icao: int) -> None:
    key = adsb.intruder_key(icao)
    assert key > 255 and adsb.icao_of_key(key) == icao
    assert all(adsb.icao_of_key(s) is None for s in (1, 2, 255))


def test_round_trip_with_the_simulator_encoder() -> None:
    from vehicle_sim.adsb import Traffic, adsb_vehicle_message, icao_of_sysid

    rng = np.random.default_rng(9)
    for _ in range(50):
        pos = rng.uniform([-300, -300, -60], [300, 300, 0])
        vel = rng.uniform(-8, 8, 3)
        msg = adsb_vehicle_message(Traffic(sysid=3, pos_ned_m=pos, vel_ned_m_s=vel), HOME)
        track = adsb.decode_track(_decode(msg), HOME)
        assert track.icao_address == icao_of_sysid(3) and track.callsign == "SIM003"
        # degE7 is 1.1 cm in latitude, mm in altitude; cm/s and cdeg in velocity
        np.testing.assert_allclose(track.pos_ned_m, pos, atol=0.02)
        assert track.vel_ned_m_s is not None
        np.testing.assert_allclose(track.vel_ned_m_s, vel, atol=0.02)

"""The mission frame: every vehicle's local position placed about one origin."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2

from gcs.geo import EARTH_RADIUS_M, Home, change_origin, ned_to_global, origin_from_home
from gcs.link.codec import MavlinkCodec
from gcs.link.tracker import TrackerConfig, VehicleTracker
from gcs.link.world import MissionFrame, VehicleOrigin
from tests.helpers.link import pack_next

CANBERRA = Home(lat_deg=-35.363261, lon_deg=149.165230, alt_m=584.0)


def _shifted(home: Home, ned: tuple[float, float, float]) -> Home:
    lat, lon, alt = ned_to_global(np.array(ned), home)
    return Home(lat_deg=lat, lon_deg=lon, alt_m=alt)


def test_the_owner_s_positions_pass_unchanged_bit_for_bit() -> None:
    own = VehicleOrigin(sysid=1, origin=CANBERRA, source="gps_global_origin")
    frame = MissionFrame.of_vehicle(own)
    p = np.array([12.345678901, -7.5, -10.0])
    assert np.array_equal(frame.from_vehicle(p, own), p)
    assert np.array_equal(frame.to_vehicle(p, own), p)


@pytest.mark.parametrize("offset_ned_m", [(10.0, 0.0, 0.0), (-250.0, 400.0, 3.0), (0.0, 5e3, 0.0)])
def test_two_vehicles_with_different_origins_meet_in_one_frame(
    offset_ned_m: tuple[float, float, float],
) -> None:
    """The intruder's origin lies ``offset_ned_m`` from ours: a point at its local p is at
    ``offset + p`` in ours, within the flat-earth bound of gcs.geo.change_origin
    (``|p_e| tan|lat| |offset_n| / R``)."""
    own = VehicleOrigin(sysid=1, origin=CANBERRA, source="gps_global_origin")
    other = VehicleOrigin(sysid=2, origin=_shifted(CANBERRA, offset_ned_m), source="home_position")
    frame = MissionFrame.of_vehicle(own)
    rng = np.random.default_rng(3)
    tan_lat = math.tan(math.radians(abs(CANBERRA.lat_deg)))
    for p in rng.uniform(-100.0, 100.0, size=(20, 3)):
        got = frame.from_vehicle(p, other)
        bound = abs(p[1]) * tan_lat * abs(offset_ned_m[0]) / EARTH_RADIUS_M
        assert np.linalg.norm(got - (np.array(offset_ned_m) + p)) <= 1.01 * bound + 1e-6
        # and back into the intruder's own frame (its setpoints, were it ours)
        np.testing.assert_allclose(frame.to_vehicle(got, other), p, atol=1e-6)


def test_origin_from_home_position_inverts_the_home_offset() -> None:
    origin = CANBERRA
    home_local = np.array([3.0, -4.0, -0.5])
    home = _shifted(origin, tuple(home_local))  # type: ignore[arg-type]
    got = origin_from_home(home, home_local)
    np.testing.assert_allclose(change_origin(np.zeros(3), got, origin), np.zeros(3), atol=1e-5)


def test_global_traffic_goes_straight_into_the_frame() -> None:
    frame = MissionFrame(origin=CANBERRA, source="configured")
    lat, lon, alt = ned_to_global(np.array([20.0, -30.0, -12.0]), CANBERRA)
    np.testing.assert_allclose(frame.from_global(lat, lon, alt), [20.0, -30.0, -12.0], atol=1e-6)
    assert frame.as_json()["origin"]["lat_deg"] == CANBERRA.lat_deg


def test_the_tracker_anchors_a_vehicle_by_its_origin_else_by_its_home() -> None:
    """GPS_GLOBAL_ORIGIN wins; HOME_POSITION (home's WGS84 and local position) implies an
    origin; a reboot forgets both (a restarted EKF sets its origin anew)."""
    mav = mavlink2.MAVLink(None, 3, 1)
    codec, tracker = MavlinkCodec(), VehicleTracker()

    def feed(msg: object, t: float) -> None:
        dec = codec.decode_datagram(pack_next(mav, msg), rx_time_s=t, peer=("127.0.0.1", 1))
        tracker.ingest_all(dec.events)

    feed(mav.local_position_ned_encode(50_000, 1.0, 2.0, -3.0, 0, 0, 0), 1.0)
    assert tracker.origin(3) is None  # no anchor yet: not to be planned against
    home = _shifted(CANBERRA, (3.0, -4.0, 0.5))
    feed(
        mav.home_position_encode(
            round(home.lat_deg * 1e7),
            round(home.lon_deg * 1e7),
            round(home.alt_m * 1e3),
            3.0,
            -4.0,
            0.5,
            [1, 0, 0, 0],
            0,
            0,
            0,
        ),
        2.0,
    )
    by_home = tracker.origin(3)
    assert by_home is not None and by_home.source == "home_position"
    np.testing.assert_allclose(change_origin(np.zeros(3), by_home.origin, CANBERRA), 0, atol=0.01)
    feed(
        mav.gps_global_origin_encode(
            round(CANBERRA.lat_deg * 1e7), round(CANBERRA.lon_deg * 1e7), 584_000, 0
        ),
        3.0,
    )
    by_origin = tracker.origin(3)
    assert by_origin is not None and by_origin.source == "gps_global_origin"
    assert by_origin.origin == Home(
        lat_deg=round(CANBERRA.lat_deg * 1e7) * 1e-7,
        lon_deg=round(CANBERRA.lon_deg * 1e7) * 1e-7,
        alt_m=584.0,
    )
    for i in range(TrackerConfig().confirm_samples):  # booted again (a run of the new clock)
        assert tracker.origin(3) is not None
        feed(mav.local_position_ned_encode(1_000 + 20 * i, 0.0, 0.0, 0.0, 0, 0, 0), 4.0 + i)
    assert tracker.origin(3) is None

"""Tests of vehicle_sim/adsb.py: the simulated ADS-B receiver, in-process and over real UDP."""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2

from gcs.geo import Home, global_to_ned
from tests.helpers.runs import cli_options, connect
from vehicle_sim.adsb import (
    ADSB_OUT_FLAGS,
    AdsbOut,
    Traffic,
    adsb_vehicle_message,
    icao_of_sysid,
)
from vehicle_sim.endpoint import EndpointConfig, VehicleEndpoint
from vehicle_sim.runner import VehicleSpec, build_autopilot, build_params

M = mavlink2
LOCALHOST = "127.0.0.1"
MavPeer = Any
SimProcess = Any


@pytest.mark.parametrize(
    ("vel_ned", "heading_cdeg", "hor_cm_s", "ver_cm_s"),
    [
        ((4.0, 0.0, 0.0), 0, 400, 0),
        ((0.0, 2.0, -1.0), 9000, 200, 100),
        ((-3.0, 0.0, 0.5), 18000, 300, -50),
        ((0.0, -1.0, 0.0), 27000, 100, 0),
        ((1.0, -1.0, 0.0), 31500, 141, 0),
    ],
)
def test_message_fields(
    vel_ned: tuple[float, float, float], heading_cdeg: int, hor_cm_s: int, ver_cm_s: int
) -> None:
    home = Home()
    msg = adsb_vehicle_message(
        Traffic(sysid=7, pos_ned_m=np.array([0.0, 0.0, -10.0]), vel_ned_m_s=np.array(vel_ned)), home
    )
    assert (msg.heading, msg.hor_velocity, msg.ver_velocity) == (heading_cdeg, hor_cm_s, ver_cm_s)
    assert msg.ICAO_address == icao_of_sysid(7) and msg.flags == ADSB_OUT_FLAGS
    assert msg.altitude == round((home.alt_m + 10.0) * 1e3) and msg.tslc == 0
    assert msg.altitude_type == M.ADSB_ALTITUDE_TYPE_PRESSURE_QNH
    assert (msg.lat, msg.lon) == (round(home.lat_deg * 1e7), round(home.lon_deg * 1e7))


def test_icao_addresses_are_distinct_24_bit() -> None:
    icaos = {icao_of_sysid(s) for s in range(1, 256)}
    assert len(icaos) == 255 and max(icaos) < 1 << 24
    with pytest.raises(ValueError):
        icao_of_sysid(0)


def test_adsb_out_rate() -> None:
    out = AdsbOut()
    traffic = [Traffic(sysid=s, pos_ned_m=np.zeros(3), vel_ned_m_s=np.zeros(3)) for s in (2, 3)]
    t = np.arange(0.0, 10.0, 0.01)
    n = sum(len(out.poll(float(ti), 4.0, traffic, Home())) for ti in t)
    assert n == pytest.approx(2 * 4 * 10, abs=2)
    assert out.poll(10.5, 0.0, traffic, Home()) == []


def _endpoint(params: dict[str, float]) -> VehicleEndpoint:
    spec = VehicleSpec(sysid=1, role="controlled", start_pos_ned_m=(0.0, 0.0, 0.0), params=params)
    store = build_params(spec, 1.0)
    rng = np.random.default_rng(0)
    return VehicleEndpoint(
        config=EndpointConfig(sysid=1),
        autopilot=build_autopilot(spec, store, rng),
        params=store,
        rng=rng,
    )


@pytest.mark.parametrize(
    ("params", "adsb_out", "streams"),
    [
        ({}, False, True),
        ({"SIM_ADSB_OUT": 1}, True, True),
        ({"SIM_ADSB_OUT": 1, "SIM_TELEM_OFF": 1}, False, False),
        ({"SIM_TELEM_OFF": 1}, False, False),
    ],
)
def test_endpoint_params_switch_traffic_and_streams(
    params: dict[str, float], adsb_out: bool, streams: bool
) -> None:
    ep = _endpoint(params)
    traffic = [Traffic(sysid=2, pos_ned_m=np.array([5.0, 1.0, -3.0]), vel_ned_m_s=np.zeros(3))]
    assert bool(ep.poll_traffic(traffic)) is adsb_out
    assert bool(ep.poll(time.time())) is streams


@pytest.mark.integration
def test_controlled_vehicle_reports_intruders_over_udp(
    start_sim: Callable[..., SimProcess], mav_peer: Callable[..., MavPeer], tmp_path: Path
) -> None:
    truth_path = tmp_path / "truth.jsonl"
    sim, peer = connect(
        start_sim,
        mav_peer,
        *cli_options(
            vehicles="controlled,intruder,intruder,intruder",
            param="SIM_ADSB_OUT=1",
            vehicle_param="4:SIM_TELEM_OFF=1",
            truth=truth_path,
        ),
    )
    got: list[tuple[float, Any]] = []
    sources: set[int] = set()
    deadline = time.monotonic() + 2.5
    while (left := deadline - time.monotonic()) > 0:
        for _t, m in peer.recv(left):
            sources.add(m.get_srcSystem())
            if m.get_type() == "ADSB_VEHICLE":
                got.append((time.time(), m))
    assert sim.stop() == 0
    time.sleep(0.2)
    assert sources == {1, 2, 3}  # sysid 4 is silent: seen only as traffic
    assert {m.get_srcSystem() for _, m in got} == {1}
    by_icao: dict[int, list[tuple[float, Any]]] = {}
    for t, m in got:
        by_icao.setdefault(m.ICAO_address, []).append((t, m))
    assert set(by_icao) == {icao_of_sysid(s) for s in (2, 3, 4)}
    for reports in by_icao.values():
        assert len(reports) >= 6  # SIM_ADSB_HZ = 4 over ~2.5 s
    truth: dict[int, list[dict[str, Any]]] = {}
    for line in truth_path.read_text().splitlines():
        rec = json.loads(line)
        truth.setdefault(rec["sysid"], []).append(rec)
    home = Home()
    for sysid in (2, 3, 4):
        t_unix = np.array([r["t_unix"] for r in truth[sysid]])
        pos = np.array([r["pos_ned_m"] for r in truth[sysid]])
        speed = np.linalg.norm(np.array([r["vel_ned_m_s"] for r in truth[sysid]]), axis=1)
        for t_rx, m in by_icao[icao_of_sysid(sysid)]:
            assert m.flags == ADSB_OUT_FLAGS and m.tslc == 0
            rep = global_to_ned(m.lat * 1e-7, m.lon * 1e-7, m.altitude * 1e-3, home)
            # the report is the truth of one physics tick: within a truth sample (50 Hz)
            # of the flown path, plus the degE7 / mm quantisation
            assert float(np.linalg.norm(pos - rep, axis=1).min()) < 0.1
            # and within the age error of the truth at its receive time: tslc = 0, so the
            # age is the stream loop's latency (one wake-up, a few ms; 0.3 s allowed)
            i = int(np.argmin(np.abs(t_unix - t_rx)))
            if abs(t_unix[i] - t_rx) < 0.05:
                err = float(np.linalg.norm(pos[i] - rep))
                assert err <= 0.1 + float(speed.max()) * 0.3, (err, sysid)
            vel = (
                m.hor_velocity * 1e-2 * math.cos(math.radians(m.heading * 1e-2)),
                m.hor_velocity * 1e-2 * math.sin(math.radians(m.heading * 1e-2)),
            )
            assert math.hypot(*vel) <= float(speed.max()) + 0.05


def test_multi_path_places_intruders_of_the_offline_multi_scenario() -> None:
    # SIM_INTR_PATH = 2: the sim's intruders are the offline multi scenario's, by order
    from vehicle_sim.runner import scenario_vehicles
    from vehicle_sim.scenarios import multi_intruder_specs

    specs = scenario_vehicles(
        ("controlled", "intruder", "intruder", "intruder"), params={"SIM_INTR_PATH": 2}
    )
    offline = multi_intruder_specs(3)
    intruders = [s for s in specs if s.role == "intruder"]
    assert [s.intruder_index for s in intruders] == [0, 1, 2]
    for spec, want in zip(intruders, offline, strict=True):
        assert spec.start_pos_ned_m == pytest.approx(want.start_pos_ned_m)
        store = build_params(spec, 1.0)
        ap = build_autopilot(spec, store, np.random.default_rng(0))
        beh = ap.config.intruder
        assert beh is not None and beh.waypoints_ned_m == want.behaviour.waypoints_ned_m
        assert beh.cruise_m_s == pytest.approx(want.behaviour.cruise_m_s)

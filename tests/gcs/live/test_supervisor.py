"""The live supervisor (gcs/live/supervisor.py), fed snapshots of a real codec and tracker.

Table-driven: vehicle states from heartbeat modes, the end conditions, link gaps and
resumes, infeasible steps; times are plain numbers (no clock, no sockets).
"""

from __future__ import annotations

from dataclasses import replace

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from gcs.link.codec import MavlinkCodec
from gcs.link.events import encode_mode
from gcs.link.tracker import VehicleSnapshot, VehicleTracker
from gcs.live.supervisor import Decision, End, Supervisor, SupervisorConfig, Watch

PX4 = mavlink2.MAV_AUTOPILOT_PX4
APM = mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA
PEER = ("127.0.0.1", 14555)
CONFIG = SupervisorConfig(
    controlled_sysid=1,
    stale_limit_s=10.0,
    link_gap_s=0.5,
    max_resumes=2,
    max_refusals=3,
    infeasible_hold_steps=3,
)


def _heartbeat(autopilot: int, mode: str, *, armed: bool = True, seq: int = 0) -> bytes:
    base, custom = encode_mode(autopilot, mode)
    if armed:
        base |= mavlink2.MAV_MODE_FLAG_SAFETY_ARMED
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    mav.seq = seq
    msg = mavlink2.MAVLink_heartbeat_message(
        mavlink2.MAV_TYPE_QUADROTOR, autopilot, base, custom, mavlink2.MAV_STATE_ACTIVE, 3
    )
    return bytes(msg.pack(mav))


class Vehicle:
    """Heartbeats through a real codec into a real tracker; snapshots at any time."""

    def __init__(self, autopilot: int = PX4) -> None:
        self.autopilot = autopilot
        self.codec = MavlinkCodec()
        self.tracker = VehicleTracker()
        self.seq = 0

    def beat(self, mode: str, rx_s: float, *, armed: bool = True) -> None:
        data = _heartbeat(self.autopilot, mode, armed=armed, seq=self.seq)
        self.seq += 1
        self.tracker.ingest_all(self.codec.decode_datagram(data, rx_time_s=rx_s, peer=PEER).events)

    def snap(self, now_s: float) -> VehicleSnapshot:
        return self.tracker.snapshot(1, now_s)


def _supervisor(autopilot: int = PX4, mode_set_s: float = 990.0) -> Supervisor:
    sup = Supervisor(CONFIG, mission_mode="OFFBOARD" if autopilot == PX4 else "GUIDED")
    sup.mode_set(mode_set_s)
    return sup


def _flying_watched(last_beat_s: float) -> tuple[Vehicle, Supervisor, Watch]:
    """A vehicle flying the plan (OFFBOARD, last heard at ``last_beat_s``), its supervisor and
    the supervisor's watch at 1000 s."""
    v = Vehicle()
    sup = _supervisor()
    v.beat("OFFBOARD", last_beat_s)
    w = sup.watch(1000.0, v.snap(1000.0), resuming=False)
    assert isinstance(w, Watch)
    return v, sup, w


def _decide(
    sup: Supervisor,
    v: Vehicle,
    w: Watch,
    now_s: float,
    *,
    own_age_s: float = 0.2,
    plan_ok: bool = True,
    resuming: bool = False,
) -> Decision:
    """``sup.decide`` at ``now_s`` on ``v``'s snapshot, against a 0.2 s downlink bound."""
    return sup.decide(
        now_s,
        v.snap(now_s),
        w,
        own_age_s=own_age_s,
        downlink_bound_s=0.2,
        plan_ok=plan_ok,
        resuming=resuming,
    )


@pytest.mark.parametrize(
    ("autopilot", "mode", "armed", "expected"),
    [
        (PX4, "OFFBOARD", True, "engaged"),
        (PX4, "AUTO.LOITER", True, "hold"),  # setpoint timeout
        (PX4, "AUTO.LAND", True, "failsafe"),
        (PX4, "AUTO.RTL", True, "failsafe"),
        (PX4, "OFFBOARD", False, "failsafe"),  # disarmed
        (PX4, "POSCTL", True, "other"),  # a pilot took over
        (APM, "GUIDED", True, "engaged"),
        (APM, "LOITER", True, "hold"),
        (APM, "BRAKE", True, "hold"),
        (APM, "RTL", True, "failsafe"),
        (APM, "LAND", True, "failsafe"),
        (APM, "STABILIZE", True, "other"),
    ],
)
def test_vehicle_state_from_the_heartbeat_mode(
    autopilot: int, mode: str, armed: bool, expected: str
) -> None:
    v = Vehicle(autopilot)
    v.beat(mode, 999.5, armed=armed)
    assert _supervisor(autopilot).vehicle_state(v.snap(1000.0)) == expected


def test_a_heartbeat_that_may_predate_the_mode_change_does_not_count() -> None:
    v = Vehicle()
    sup = _supervisor(mode_set_s=999.8)  # OFFBOARD acknowledged 0.2 s before this heartbeat
    v.beat("AUTO.LOITER", 1000.0)
    assert sup.vehicle_state(v.snap(1000.0)) == "engaged"
    v.beat("AUTO.LOITER", 1000.4)  # one received 0.6 s after the ACK does count
    assert sup.vehicle_state(v.snap(1000.5)) == "hold"


@pytest.mark.parametrize(
    ("mode", "armed", "last_beat_s", "status"),
    [
        ("OFFBOARD", True, 989.0, "vehicle_lost"),  # 11 s of silence > 10 s
        ("AUTO.LAND", True, 999.0, "vehicle_failsafe"),
        ("OFFBOARD", False, 999.0, "vehicle_failsafe"),
        ("POSCTL", True, 999.0, "mode_changed"),
    ],
)
def test_the_heartbeat_ends_the_mission(
    mode: str, armed: bool, last_beat_s: float, status: str
) -> None:
    v = Vehicle()
    v.beat(mode, last_beat_s, armed=armed)
    out = _supervisor(mode_set_s=900.0).watch(1000.0, v.snap(1000.0), resuming=False)
    assert isinstance(out, End) and out.status == status and "sysid 1" in out.reason


def test_silence_is_watched_and_the_longest_kept() -> None:
    v = Vehicle()
    sup = _supervisor()
    v.beat("OFFBOARD", 995.0)
    out = sup.watch(1000.0, v.snap(1000.0), resuming=False)
    assert isinstance(out, Watch) and out.silence_s == pytest.approx(5.0)
    v.beat("OFFBOARD", 1000.5)
    sup.watch(1001.0, v.snap(1001.0), resuming=False)
    assert sup.longest_silence_s == pytest.approx(5.0)


def test_a_holding_vehicle_is_resumed_up_to_max_resumes_then_the_mission_ends() -> None:
    v = Vehicle()
    sup = _supervisor()
    t = 1000.0
    for n in range(CONFIG.max_resumes):
        v.beat("AUTO.LOITER", t - 0.05)
        w = sup.watch(t, v.snap(t), resuming=False)
        assert isinstance(w, Watch) and w.vehicle == "hold"
        d = _decide(sup, v, w, t)
        assert d.hold and d.resume and sup.resumes == n + 1
        # while the switch is under way no second one starts
        again = _decide(sup, v, w, t, resuming=True)
        assert again.hold and not again.resume
        t += 1.0
    v.beat("AUTO.LOITER", t - 0.05)
    out = sup.watch(t, v.snap(t), resuming=False)
    assert isinstance(out, End) and out.status == "vehicle_failsafe"
    assert f"{CONFIG.max_resumes} of {CONFIG.max_resumes} resumes used" in out.reason


def test_refused_resumes_end_the_mission_with_the_vehicles_reason() -> None:
    v = Vehicle()
    sup = Supervisor(replace(CONFIG, max_resumes=10, max_refusals=2), mission_mode="OFFBOARD")
    sup.mode_set(990.0)
    sup.resume_refused("mode OFFBOARD: refused by sysid 1 (MAV_RESULT 4)")
    sup.resume_refused("mode OFFBOARD: refused by sysid 1 (MAV_RESULT 4)")
    v.beat("AUTO.LOITER", 999.9)
    out = sup.watch(1000.0, v.snap(1000.0), resuming=False)
    assert isinstance(out, End) and out.status == "vehicle_failsafe"
    assert "MAV_RESULT 4" in out.reason


def test_a_link_gap_holds_and_so_does_a_mode_not_heard_since() -> None:
    v, sup, w = _flying_watched(999.0)
    # own measurement 0.8 s old against a 0.2 s bound: 0.6 s > link_gap_s 0.5
    gap = _decide(sup, v, w, 1000.0, own_age_s=0.8)
    assert gap.hold and gap.gap and not gap.resume
    # the link is back, but the newest heartbeat is from before the gap: still hold
    back = _decide(sup, v, w, 1000.1)
    assert back.hold and back.mode_unknown and not back.gap
    # a heartbeat after the gap tells the mode: fly the plan again
    v.beat("OFFBOARD", 1000.15)
    fly = _decide(sup, v, w, 1000.2)
    assert not (fly.hold or fly.mode_unknown or fly.gap)
    assert sup.hold_steps == 2 and sup.infeasible_steps == 0


def test_unsolved_steps_in_a_row_end_the_mission_but_holds_do_not_count() -> None:
    v, sup, w = _flying_watched(999.9)

    def step(*, ok: bool, own_age_s: float = 0.2, now: float = 1000.0) -> End | None:
        _decide(sup, v, w, now, own_age_s=own_age_s, plan_ok=ok)
        return sup.infeasible_end("INFEASIBLE", [])

    assert step(ok=False) is None and step(ok=False) is None
    assert step(ok=True) is None  # a solved step resets the run
    assert step(ok=False) is None and step(ok=False) is None
    assert step(ok=False, own_age_s=2.0) is None  # a held step (a gap) neither counts nor resets
    v.beat("OFFBOARD", 1000.05)  # heard after the gap: its mode is known again
    end = step(ok=False, now=1000.1)
    assert isinstance(end, End) and end.status == "infeasible_hold"
    assert "no safe plan for 3 steps" in end.reason and sup.infeasible_steps == 5


def test_silent_intruders_are_named_in_the_infeasible_end() -> None:
    v, sup, w = _flying_watched(999.9)
    for _ in range(CONFIG.infeasible_hold_steps):
        _decide(sup, v, w, 1000.0, plan_ok=False)
    end = sup.infeasible_end("INFEASIBLE", ["intruder sysid 2 silent for 3.0 s"])
    assert end is not None and "intruder sysid 2 silent for 3.0 s" in end.reason


def test_a_vehicle_that_restarted_ends_the_mission() -> None:
    """Its boot time going back (the tracker counts a reboot) ends the mission
    ``vehicle_lost``: whatever it was told is gone."""
    veh = Vehicle(APM)
    sup = _supervisor(APM)
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)

    def position(time_boot_ms: int, rx_s: float) -> None:
        msg = mav.local_position_ned_encode(time_boot_ms, 0.0, 0.0, -10.0, 0.0, 0.0, 0.0)
        data = bytes(msg.pack(mav))
        mav.seq = (mav.seq + 1) % 256
        veh.tracker.ingest_all(veh.codec.decode_datagram(data, rx_time_s=rx_s, peer=PEER).events)

    veh.beat("GUIDED", 999.5)
    position(600_000, 999.6)
    assert isinstance(sup.watch(1000.0, veh.snap(1000.0), resuming=False), Watch)
    position(600_100, 1000.05)
    assert isinstance(sup.watch(1000.1, veh.snap(1000.1), resuming=False), Watch)
    for i in range(veh.tracker.config.confirm_samples):  # booted again: a run of its clock
        assert isinstance(sup.watch(1000.2, veh.snap(1000.2), resuming=False), Watch)
        position(1_500 + 20 * i, 1000.2)
    assert veh.snap(1000.2).counters.reboots == 1
    end = sup.watch(1000.2, veh.snap(1000.2), resuming=False)
    assert isinstance(end, End) and end.status == "vehicle_lost"
    assert "restarted" in end.reason


def test_a_hold_is_acted_on_at_its_first_heartbeat_an_end_only_once_repeated() -> None:
    """After a link gap the vehicle's first heartbeat shows its setpoint-timeout hold: the
    supervisor holds and resumes at once (only our own mode command again, harmless if the
    heartbeat was forged). A LAND is an end only once the next heartbeat repeats it, and a
    forged LOITER between LAND heartbeats does not turn a failsafe into a hold."""
    v, sup, w = _flying_watched(999.5)
    _decide(sup, v, w, 1001.0, own_age_s=2.0)  # a gap
    v.beat("AUTO.LOITER", 1001.5)  # heard again: its first heartbeat since
    w = sup.watch(1001.6, v.snap(1001.6), resuming=False)
    assert isinstance(w, Watch) and w.vehicle == "hold"
    d = _decide(sup, v, w, 1001.6)
    assert d.resume and not d.mode_unknown

    v, sup, _ = _flying_watched(999.5)
    v.beat("AUTO.LAND", 1000.5)
    assert isinstance(sup.watch(1000.6, v.snap(1000.6), resuming=False), Watch)  # not yet
    v.beat("AUTO.LAND", 1001.5)
    v.beat("AUTO.LOITER", 1001.7)  # forged between two LANDs
    end = sup.watch(1001.8, v.snap(1001.8), resuming=False)
    assert isinstance(end, End) and end.status == "vehicle_failsafe"


def test_an_unrepeated_hold_cannot_use_up_the_resumes_and_end_the_mission() -> None:
    """Resumes exhausted, a hold that waits for its repeat is no end (a forged one could
    otherwise end the mission); the believed hold is."""
    v, sup, w = _flying_watched(999.5)
    sup.resumes = CONFIG.max_resumes
    v.beat("AUTO.LOITER", 1000.5)
    w = sup.watch(1000.6, v.snap(1000.6), resuming=False)
    assert isinstance(w, Watch) and w.vehicle == "hold"
    v.beat("AUTO.LOITER", 1001.5)
    end = sup.watch(1001.6, v.snap(1001.6), resuming=False)
    assert isinstance(end, End) and end.status == "vehicle_failsafe"

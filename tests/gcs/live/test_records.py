"""Step records (gcs/live/records.py): the measured separation, the step-log line's keys."""

from __future__ import annotations

import numpy as np
import pytest

from gcs.live.records import MeasurementRecord, measured_separations


def _meas(sysid: int, pos: list[float], vel: list[float], step: int) -> MeasurementRecord:
    return MeasurementRecord(
        sysid=sysid,
        pos_ned_m=np.array(pos),
        vel_ned_m_s=np.array(vel),
        t_unix=1000.0,
        age_s=0.2,
        meas_step=step,
        meas_step_t_unix=1000.0,
        stale=False,
    )


def test_separation_carries_the_intruder_to_the_own_measurement_step() -> None:
    own = _meas(1, [0.0, 0.0, -10.0], [1.0, 0.0, 0.0], 58)
    # intruder measured one step before us, moving 5 m/s east: 0.5 m more east
    intr = _meas(2, [3.0, 4.0, -10.0], [0.0, 5.0, 0.0], 57)
    assert measured_separations(own, [intr], 0.1) == {2: pytest.approx(float(np.hypot(3.0, 4.5)))}
    far = _meas(3, [30.0, 0.0, -10.0], [0.0, 0.0, 0.0], 58)
    seps = measured_separations(own, [far, intr], 0.1)
    assert seps == {2: pytest.approx(float(np.hypot(3, 4.5))), 3: pytest.approx(30.0)}
    assert min(seps.values()) == pytest.approx(float(np.hypot(3, 4.5)))  # the step's figure
    assert measured_separations(own, [], 0.1) == {}


def test_a_measurement_record_keeps_the_step_log_keys() -> None:
    keys = set(_meas(1, [0, 0, 0], [0, 0, 0], 1).as_json())
    assert keys == {
        "sysid",
        "pos_ned_m",
        "vel_ned_m_s",
        "t_unix",
        "age_s",
        "meas_step",
        "meas_step_t_unix",
        "stale",
    }


def test_the_step_log_line_keeps_its_keys() -> None:
    # one real step of the mission core, wrapped as the runner wraps it
    from gcs.core.compensation import CommandHistory
    from gcs.core.mission import IntruderMeasurement, MissionConfig, MissionCore, OwnMeasurement
    from gcs.live.records import CommandSent, LinkState, PlanningDelays, StepRecord

    core = MissionCore(MissionConfig(model="double_integrator3"))
    own = np.zeros(6)
    own[:3] = [0.0, 0.0, -10.0]
    intr = np.array([10.0, 1.0, -10.0, -1.0, 0.0, 0.0])
    out = core.step(
        60,
        OwnMeasurement(state=own, step=59),
        [IntruderMeasurement(sysid=2, state=intr, step=59)],
        CommandHistory(),
        1,
    )
    rec = StepRecord(
        t_unix=1000.0,
        t_origin=994.0,
        dt_s=0.1,
        output=out,
        own=_meas(1, [0, 0, -10], [0, 0, 0], 59),
        intruders=(_meas(2, [10, 1, -10], [-1, 0, 0], 59),),
        command=CommandSent(
            pos_ned_m=np.zeros(3),
            vel_ned_m_s=np.zeros(3),
            acc_ned_m_s2=np.zeros(3),
            u=out.u,
            source="mpc",
        ),
        link=LinkState(
            silence_s=0.3,
            own_age_s=0.1,
            gap=False,
            mode="OFFBOARD",
            mode_unknown=False,
            vehicle="engaged",
            resumes=0,
        ),
        delays=PlanningDelays(
            uplink_steps=1,
            downlink_steps=1,
            uplink_floor_ms=100.0,
            downlink_floor_ms=100.0,
            downlink_ms=None,
            uplink_ms=None,
            rtt_ms=None,
        ),
        separation_m=None,
    )
    line = rec.as_json()
    assert set(line) == {
        "t_unix",
        "step",
        "own",
        "intruders",
        "predicted_sets",
        "own_predicted",
        "halfspaces",
        "plan",
        "command",
        "link",
        "solver",
        "delays",
        "frame",  # which local frame the positions are in (None: made without one)
        "spoof_suspected",  # sysids whose reports the reachability gate rejected at the step
        "separation_m",  # smallest measured separation at the step (None: no intruder)
        "below_safety_radius",  # intruders measured inside the safety radius at the step
        "estimator_resets",  # delayed-output filters started again at the step
    }
    assert line["frame"] is None and line["spoof_suspected"] == []
    assert set(line["predicted_sets"][0]) == {
        "sysid",
        "t_unix",
        "target_step",
        "plan_index",
        "center_ned_m",
        "shape_m2",
    }
    assert set(line["command"]) == {
        "pos_ned_m",
        "vel_ned_m_s",
        "acc_ned_m_s2",
        "u",
        "effect_step",
        "source",
        "content",  # what the SET_POSITION_TARGET_LOCAL_NED carried (gcs.live.guided)
    }
    assert set(line["link"]) == {
        "silence_s",
        "own_age_s",
        "gap",
        "mode",
        "mode_unknown",
        "vehicle",
        "resumes",
    }
    assert set(line["delays"]) == {
        "uplink_steps",
        "downlink_steps",
        "uplink_floor_ms",
        "downlink_floor_ms",
        "downlink_ms",
        "uplink_ms",
        "rtt_ms",
    }
    assert set(line["solver"]) == {"status", "solve_time_ms", "reason", "solver_fallback"}
    assert set(line["plan"]) == {"t_unix", "pos_ned_m", "fallback"}
    assert line["step"] == 60 and line["plan"]["t_unix"][0] == pytest.approx(994.0 + 6.1)

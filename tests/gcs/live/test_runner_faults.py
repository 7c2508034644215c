"""Issue 5 acceptance 7: the intruder goes silent mid-mission (its simulator is killed);
issue 8: the runner's stale limit and how it reads the vehicle's mode after a link loss.

Its newest measurement then ages: the predicted sets grow with that age until no
safe plan exists, and the mission ends in ``infeasible_hold`` with the reason,
leaving the controlled vehicle holding. Real ``delaygcs sim``/``run`` processes on
127.0.0.1.
"""

from __future__ import annotations

import time

import numpy as np
import pytest

from gcs import thesis
from gcs.live.config import RunnerConfig
from gcs.steplog import read_jsonl
from tests.helpers.runs import LiveFlight, evaluate, summary_of, wait_steps


@pytest.mark.integration
@pytest.mark.slow
def test_silent_intruder_sets_grow_with_age_and_mission_holds(flight: LiveFlight) -> None:
    run = flight.run("avoidance", timeout_s=60, extra=("--infeasible-hold-s", "2", "--json"))
    truth_c, truth_i = flight.truth, flight.dir / "truth_i.jsonl"
    ctrl = flight.sim(vehicles=None)
    intruder = flight.sim(vehicles=None, sysid=2, truth=truth_i, extra=("--role", "intruder"))
    steps_log = flight.steps
    wait_steps(steps_log, 30, 45)
    intruder.proc.kill()  # silent at once: no goodbye, no more telemetry
    intruder.proc.wait(10)
    t_kill = time.time()
    summary = summary_of(run, 40)
    assert summary["status"] == "infeasible_hold", summary
    assert "intruder sysid 2 silent" in summary["reason"], summary
    assert summary["goal_reached"] is False

    lines = list(read_jsonl(steps_log))
    after = [ln for ln in lines if ln["t_unix"] > t_kill + 0.5 and ln["intruders"]]
    assert len(after) >= 10
    ages = np.array([ln["intruders"][0]["age_s"] for ln in after])
    first = [ln["predicted_sets"][0] for ln in after]
    size = np.array([np.trace(np.array(ps["shape_m2"])) for ps in first])
    # the newest measurement only ages: it was taken before the kill (50 ms for the mapping
    # of the vehicle's clock to ours)
    assert np.all(np.diff(ages) > 0)
    assert np.all(ages >= np.array([ln["t_unix"] for ln in after]) - t_kill - 0.05)
    # the first set is predicted to the effect step, which also follows the measured uplink
    # delay: between steps with the same uplink delay the set only grows
    tau_u = np.array([ln["delays"]["uplink_steps"] for ln in after])
    same = np.diff(tau_u) == 0
    assert same.any() and np.all(np.diff(size)[same] > 0)
    # and it is sound: it holds every position the intruder reaches at constant acceleration
    # on the bound's axes, c + v t +- a t^2 / 2, so shape_ii >= (a_i t^2 / 2)^2 with t from
    # the measurement's grid step to the set's target step
    acc = np.array([thesis.INTRUDER_MAX_ACC_H_M_S2] * 2 + [thesis.INTRUDER_MAX_ACC_V_M_S2])
    for ln, ps in zip(after, first, strict=True):
        t = ps["t_unix"] - ln["intruders"][0]["meas_step_t_unix"]
        floor = (0.5 * acc * t**2) ** 2
        assert np.all(np.diag(np.array(ps["shape_m2"])) >= floor * (1 - 1e-9)), (t, ps)
    assert {ln["solver"]["status"] for ln in after[-5:]} - {"SOLVED", "ALMOST_SOLVED"}

    # safe while the intruder flew, and the controlled vehicle is left holding
    metrics = evaluate(steps_log, [truth_c, truth_i], 100)
    assert metrics["containment_rate"] == 1.0
    assert metrics["collision"] is False
    assert metrics["min_separation_m"] >= thesis.SAFETY_RADIUS_M
    time.sleep(1.5)
    ctrl.stop()
    own = [r for r in read_jsonl(truth_c) if r["sysid"] == 1]
    assert own[-1]["pos_ned_m"][2] < -thesis.ALTITUDE_M + 1.0  # still in the air
    assert float(np.linalg.norm(own[-1]["vel_ned_m_s"])) < 0.5


# --- the stale limit and the vehicle's mode after a link loss (issue 8), sans sockets ---


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("stale_limit_s", 0.5),
        ("stale_limit_s", float("nan")),
        ("stale_limit_s", float("inf")),
        ("stale_limit_s", -3.0),
        ("link_gap_s", 0.0),
        ("link_gap_s", float("nan")),
        ("max_resumes", -1),
    ],
)
def test_runner_config_rejects_bad_link_fault_settings(field: str, value: float) -> None:
    with pytest.raises(ValueError, match=field):
        RunnerConfig(**{field: value})  # type: ignore[arg-type]


def test_runner_config_stale_limit_default_is_above_the_vehicle_failsafe() -> None:
    cfg = RunnerConfig()
    # the simulator lands FS_GCS_TIMEOUT + FS_GCS_LAND_S = 3 + 5 s after losing the GCS
    assert cfg.stale_limit_s > 3.0 + 5.0 and cfg.max_resumes >= 1
    assert RunnerConfig(stale_limit_s=1.0).stale_limit_s == 1.0

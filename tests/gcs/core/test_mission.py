"""One step of Algorithm 5 (gcs/core/mission.py), table-driven: delays, measurement gaps,
infeasible steps, several intruders, and the configuration it accepts."""

from __future__ import annotations

import numpy as np
import pytest

from gcs.core.compensation import CommandHistory, SentCommand
from gcs.core.mission import IntruderMeasurement, MissionConfig, MissionCore, OwnMeasurement
from gcs.core.mpc import MPCConfig, MPCStatus
from gcs.core.sets import Ellipsoid

DI = "double_integrator3"
GOAL = (20.0, 0.0, -10.0)


def _core(**kw: object) -> MissionCore:
    base = {"model": DI, "goal_ned_m": GOAL, "horizon_steps": 9}
    return MissionCore(MissionConfig(**{**base, **kw}))  # type: ignore[arg-type]


def _own(step: int, pos: tuple[float, float, float] = (0.0, 0.0, -10.0)) -> OwnMeasurement:
    return OwnMeasurement(state=np.array([*pos, 0.0, 0.0, 0.0]), step=step)


def _intruder(
    sysid: int, step: int, pos: tuple[float, float, float], vel: tuple[float, float, float]
) -> IntruderMeasurement:
    return IntruderMeasurement(sysid=sysid, state=np.array([*pos, *vel]), step=step)


@pytest.mark.parametrize(
    ("tau_u", "tau_d"),
    [(1, 1), (2, 2), (3, 1), (1, 4), (4, 4)],
)
def test_the_plan_starts_where_the_command_lands_and_sets_are_predicted_to_its_steps(
    tau_u: int, tau_d: int
) -> None:
    core = _core(uplink_steps=tau_u, downlink_steps=tau_d)
    k = 50
    meas = _intruder(2, k - tau_d, (12.0, 2.0, -10.0), (-1.0, 0.0, 0.0))
    out = core.step(k, _own(k - tau_d), [meas], CommandHistory(), tau_u)
    assert out.effect_step == k + tau_u
    targets = [p.target_step for p in out.predicted_sets]
    assert targets == [k + tau_u + j for j in range(1, 10)]
    assert [p.plan_index for p in out.predicted_sets] == list(range(1, 10))
    # every predicted set is sound for the measured intruder flying on unchanged
    for p in out.predicted_sets:
        t = (p.target_step - meas.step) * core.config.dt_s
        drift = meas.state[:3] + meas.state[3:] * t
        assert Ellipsoid(center=p.center_ned_m, shape=p.shape_m2).contains(drift)
    assert out.status.ok and out.result.plan_states.shape == (10, 6)


@pytest.mark.parametrize("gap_steps", [0, 3, 10])
def test_an_older_intruder_measurement_gives_larger_sets(gap_steps: int) -> None:
    # the set grows with the measurement's age (thesis Alg. 1 from the newest measurement)
    core = _core()
    k = 50
    fresh = core.step(
        k, _own(k - 1), [_intruder(2, k - 1, (12.0, 2.0, -10.0), (0, 0, 0))], CommandHistory()
    )
    old = _core().step(
        k,
        _own(k - 1),
        [_intruder(2, k - 1 - gap_steps, (12.0, 2.0, -10.0), (0, 0, 0))],
        CommandHistory(),
    )
    tr_fresh = np.trace(fresh.predicted_sets[0].shape_m2)
    tr_old = np.trace(old.predicted_sets[0].shape_m2)
    assert (tr_old > tr_fresh) if gap_steps else (tr_old == pytest.approx(tr_fresh))


def test_commands_in_flight_move_the_predicted_own_state() -> None:
    core = _core(uplink_steps=3, downlink_steps=1)
    k = 20
    flying = CommandHistory().append(SentCommand(send_step=k - 1, u=np.array([1.0, 0, 0])))
    still = core.step(k, _own(k - 1), [], CommandHistory(), 3)
    moving = _core(uplink_steps=3, downlink_steps=1).step(k, _own(k - 1), [], flying, 3)
    assert still.own_predicted[3] == pytest.approx(0.0)  # hovering: no velocity
    assert moving.own_predicted[3] > 0.0  # the accepted command accelerates north


def test_an_intruder_set_around_the_drone_is_infeasible_and_falls_back() -> None:
    core = _core()
    k = 50
    # an intruder at the drone's own position: no plan keeps out of its grown set
    out = core.step(
        k, _own(k - 1), [_intruder(2, k - 1, (0.0, 0.0, -10.0), (0, 0, 0))], CommandHistory()
    )
    assert not out.status.ok and out.result.fallback
    assert out.status in (MPCStatus.INFEASIBLE, MPCStatus.NUMERICAL_ERROR)
    assert np.all(np.isfinite(out.u))


@pytest.mark.parametrize("n", [1, 2, 3])
def test_one_half_space_set_per_intruder_and_one_predicted_set_per_plan_step(n: int) -> None:
    core = _core(n_intruders=n)
    k = 50
    meas = [
        _intruder(2 + i, k - 1, (10.0 + 3 * i, 4.0 - 4 * i, -10.0), (0, 0, 0)) for i in range(n)
    ]
    out = core.step(k, _own(k - 1), meas, CommandHistory())
    assert len(out.halfspaces) == n and all(h.n_steps == 9 for h in out.halfspaces)
    assert sorted({p.sysid for p in out.predicted_sets}) == [2 + i for i in range(n)]
    assert len(out.predicted_sets) == 9 * n
    # the per-set view is the stacked one, intruder-major, set for set
    assert [s.sysid for s in out.intruder_sets] == [2 + i for i in range(n)]
    flat = [(s, j) for s in out.intruder_sets for j in range(9)]
    for p, (s, j) in zip(out.predicted_sets, flat, strict=True):
        assert (p.sysid, p.plan_index, p.target_step) == (s.sysid, j + 1, s.target_steps[j])
        np.testing.assert_array_equal(p.center_ned_m, s.centers_ned_m[j])
        np.testing.assert_array_equal(p.shape_m2, s.shapes_m2[j])
    if out.status.ok:  # the plan keeps out of every intruder's half-spaces
        plan = out.result.plan_states[1:, :3]
        assert all(h.margins(plan).min() >= -1e-5 for h in out.halfspaces)


def test_more_intruders_than_the_mission_is_sized_for_are_refused() -> None:
    core = _core(n_intruders=1)
    meas = [_intruder(s, 49, (10.0, 5.0 * s, -10.0), (0, 0, 0)) for s in (2, 3)]
    with pytest.raises(ValueError, match="intruder"):
        core.step(50, _own(49), meas, CommandHistory())


@pytest.mark.parametrize(
    ("mpc", "word"),
    [
        (MPCConfig(model=DI, horizon_steps=15), "horizon_steps 15"),
        (MPCConfig(model=DI, horizon_steps=9, dt_s=0.05), "dt_s 0.05"),
        (MPCConfig(model="quadrotor12", horizon_steps=9), "model 'quadrotor12'"),
        (MPCConfig(model=DI, horizon_steps=9, n_intruders=1), "n_intruders 1"),
    ],
)
def test_a_config_whose_mpc_disagrees_is_rejected_when_built(mpc: MPCConfig, word: str) -> None:
    with pytest.raises(ValueError, match="disagrees") as err:
        MissionConfig(model=DI, horizon_steps=9, n_intruders=2, mpc=mpc)
    assert word in str(err.value)


def test_a_config_whose_mpc_agrees_is_taken_as_it_is() -> None:
    mpc = MPCConfig(model=DI, horizon_steps=9, n_intruders=2, time_limit_s=None)
    cfg = MissionConfig(model=DI, horizon_steps=9, n_intruders=2, mpc=mpc)
    assert cfg.mpc_config() is mpc


def test_a_measurement_outside_the_output_filters_set_resets_it_and_raises_nothing() -> None:
    """Algorithm 2 (issue 18 point 2): the intruder's reports agree with its model, then one
    lies 5 m off (noise far above the 0.05 m bound, a forged or mistimed report). The
    measurement cut of Eqs. 2.8-2.12 is empty: the step does not raise, the filter starts
    again from that measurement (counted with its gap), and the next set holds it."""
    core = _core(estimator="delayed_output")
    reports = [(10.0 + 0.1 * k, 0.0, -10.0) for k in range(5)] + [(10.5, 5.0, -10.0)]
    out = None
    for k, pos in enumerate(reports):
        out = core.step(
            50 + k,
            _own(49 + k),
            [_intruder(2, 49 + k, pos, (1.0, 0.0, 0.0))],
            CommandHistory(),
        )
        if k < 5:
            assert out.estimator_resets == ()
    assert out is not None
    (reset,) = out.estimator_resets
    assert reset.sysid == 2 and reset.step == 54
    assert reset.gap_m == pytest.approx(5.0, abs=0.2)
    first = out.predicted_sets[0]  # one step on from the reset measurement
    shape = np.asarray(first.shape_m2)
    d = np.asarray(reports[-1]) - np.asarray(first.center_ned_m)
    assert float(d @ np.linalg.pinv(shape) @ d) <= 1.0 + 1e-9  # the report is inside


def test_delayed_state_tables_are_shared_and_do_not_depend_on_how_they_grew() -> None:
    # every MissionCore of one intruder model reads one table (a campaign builds thousands);
    # grown in steps, at once or from several threads, its rows must be the same numbers
    import threading

    from gcs.core.mission import _DelayedStateTables, intruder_prediction_model

    a, b = _core(), _core(goal_ned_m=(-5.0, 3.0, -8.0), uplink_steps=3)
    assert a._ds_tables is b._ds_tables
    assert _core(intruder_max_acc_h_m_s2=1.0)._ds_tables is not a._ds_tables
    model, w, _ = intruder_prediction_model(a.config)
    at_once = _DelayedStateTables(model, w).upto(70)
    stepped = _DelayedStateTables(model, w)
    for n in (1, 2, 5, 9, 33, 70):
        stepped.upto(n)
    raced = _DelayedStateTables(model, w)
    threads = [threading.Thread(target=raced.upto, args=(n,)) for n in (70, 3, 40, 12)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for tab in (stepped.upto(70), raced.upto(70)):
        for name in ("powers", "offsets", "shapes"):
            got, want = getattr(tab, name), getattr(at_once, name)
            np.testing.assert_array_equal(got[:71], want[:71])
        np.testing.assert_array_equal(tab.eigh[1][:71], at_once.eigh[1][:71])

"""Own-vehicle delay compensation against an independently simulated delayed plant."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs.core.compensation import CommandHistory, SentCommand, applied_input, predict_own_state
from gcs.core.models import double_integrator3, quadrotor12

MODELS = {"quadrotor12": quadrotor12(0.1), "double_integrator3": double_integrator3(0.1)}


def simulate_delayed_plant(
    a: np.ndarray, b: np.ndarray, x0: np.ndarray, inputs: np.ndarray, tau_u: int
) -> np.ndarray:
    """Truth: the command sent at step j arrives at step j + tau_u and is held from then on.

    Written as an arrival queue, independently of ``applied_input``.
    """
    n_steps = inputs.shape[0]
    arrivals = {j + tau_u: inputs[j] for j in range(n_steps)}
    held = np.zeros(b.shape[1])
    xs = [x0]
    for s in range(n_steps + tau_u):
        if s in arrivals:
            held = arrivals[s]
        xs.append(a @ xs[-1] + b @ held)
    return np.array(xs)


@pytest.mark.parametrize("model", sorted(MODELS))
@pytest.mark.parametrize("tau_u", range(6))
def test_prediction_equals_truth_for_every_delay(model: str, tau_u: int) -> None:
    a, b = MODELS[model]
    rng = np.random.default_rng(100 + tau_u)
    n_steps = 40
    inputs = rng.normal(scale=0.05, size=(n_steps, b.shape[1]))
    x0 = rng.normal(size=a.shape[0])
    truth = simulate_delayed_plant(a, b, x0, inputs, tau_u)
    history = CommandHistory()
    checked = 0
    for k in range(n_steps):
        tau_d = int(rng.integers(0, 6))  # the downlink delay varies per call
        meas_step = k - tau_d
        if meas_step >= 0:
            pred = predict_own_state(a, b, truth[meas_step], meas_step, history, tau_u, k + tau_u)
            scale = max(1.0, float(np.max(np.abs(truth[k + tau_u]))))
            np.testing.assert_allclose(pred, truth[k + tau_u], rtol=0, atol=1e-9 * scale)
            checked += 1
            # later calls may use older measurements (tau_d varies): prune at the oldest
            history = history.prune(k - 5, tau_u_max_steps=5)
        history = history.append(SentCommand(send_step=k, u=inputs[k]))
    assert checked >= n_steps - 5
    assert len(history.commands) <= 5 + 6  # pruning keeps only what can still matter


def test_without_compensation_the_prediction_is_wrong() -> None:
    # the test above can fail: ignoring the commands in flight misses the truth
    a, b = MODELS["double_integrator3"]
    rng = np.random.default_rng(7)
    inputs = rng.normal(scale=0.5, size=(20, 3))
    truth = simulate_delayed_plant(a, b, np.zeros(6), inputs, tau_u=3)
    pred = predict_own_state(a, b, truth[10], 10, (), 3, 13)
    assert np.max(np.abs(pred - truth[13])) > 1e-3


@settings(max_examples=40, deadline=None)
@given(
    tau_u=st.integers(0, 5),
    tau_d=st.integers(0, 5),
    seed=st.integers(0, 2**31 - 1),
    prune_first=st.booleans(),
)
def test_pruned_history_predicts_the_same(
    tau_u: int, tau_d: int, seed: int, prune_first: bool
) -> None:
    a, b = MODELS["quadrotor12"]
    rng = np.random.default_rng(seed)
    k = 15
    cmds = [SentCommand(send_step=j, u=rng.normal(scale=0.1, size=4)) for j in range(k)]
    full = CommandHistory(commands=tuple(cmds))
    meas_step = k - tau_d
    pruned = full.prune(meas_step, tau_u_max_steps=5) if prune_first else full
    x = rng.normal(size=12)
    p_full = predict_own_state(a, b, x, meas_step, full.commands, tau_u, k + tau_u)
    p_pruned = predict_own_state(a, b, x, meas_step, pruned, tau_u, k + tau_u)
    np.testing.assert_allclose(p_pruned, p_full, rtol=0, atol=1e-12)


def test_applied_input_is_zero_order_hold() -> None:
    cmds = [SentCommand(send_step=s, u=np.array([float(s)])) for s in (2, 5, 6)]
    default = np.array([-1.0])
    got = [float(applied_input(cmds, s, 2, default)[0]) for s in range(10)]
    assert got == [-1.0, -1.0, -1.0, -1.0, 2.0, 2.0, 2.0, 5.0, 6.0, 6.0]


def test_history_is_a_value() -> None:
    h0 = CommandHistory(max_len=2)
    h1 = h0.append(SentCommand(send_step=0, u=np.zeros(2)))
    h3 = h1.append(SentCommand(send_step=1, u=np.ones(2))).append(
        SentCommand(send_step=4, u=np.ones(2))
    )
    assert h0.commands == ()
    assert [c.send_step for c in h3.commands] == [1, 4]
    with pytest.raises(ValueError, match="not after"):
        h3.append(SentCommand(send_step=4, u=np.ones(2)))
    with pytest.raises(ValueError):
        h3.commands[0].u[0] = 3.0


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"tau_u_steps": -1}, "tau_u_steps"),
        ({"target_step": 2}, "before meas_step"),
        ({"x_meas": np.zeros(5)}, "shapes"),
        ({"u_default": np.zeros(2)}, "u_default"),
    ],
)
def test_bad_arguments_raise(kwargs: dict[str, object], match: str) -> None:
    a, b = MODELS["double_integrator3"]
    args: dict[str, object] = {
        "a": a,
        "b": b,
        "x_meas": np.zeros(6),
        "meas_step": 5,
        "commands_in_flight": (),
        "tau_u_steps": 1,
        "target_step": 6,
    }
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        predict_own_state(**args)  # type: ignore[arg-type]

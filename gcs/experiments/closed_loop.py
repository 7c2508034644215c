r"""The one offline closed loop around :meth:`gcs.core.mission.MissionCore.step`.

Thesis §3.3, Algorithm 5, with the link as a schedule of steps instead of sockets:
at GCS step ``k`` the GCS has the newest own and intruder measurements that have
arrived by ``k`` (:class:`LinkSchedule`), plans, and sends; the vehicle flies the
newest-sent command that has arrived, from its arrival (as the simulator's endpoint
applies SET_POSITION_TARGET_LOCAL_NED on receipt). What flies the commands is an
:class:`OfflinePlant`: the MPC's own linear model for the thesis scenarios
(:mod:`gcs.experiments.loop`), the simulator's autopilot on its 6-DOF plant for the
campaign (:mod:`gcs.experiments.campaign`). Both count what they measure with
:class:`gcs.experiments.tally.StepTally`, here, once.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from gcs.core.compensation import CommandHistory, SentCommand
from gcs.core.mission import (
    IntruderMeasurement,
    MissionConfig,
    MissionCore,
    OwnMeasurement,
    StepOutput,
)
from gcs.core.models import POS
from gcs.experiments.tally import StepTally
from vehicle_sim.noise import uniform_in_ball

NOISE_STREAM = 1
"""Second word of the seed of an offline run's measurement-noise generator,
``default_rng([seed, NOISE_STREAM])``: a stream of its own, so a run with noise flies the
same intruder paths and link draws as the same seed without."""

_NEVER = np.iinfo(np.int64).max // 2
"""Arrival step of a command that was never sent."""


@dataclass(frozen=True, kw_only=True)
class LinkSchedule:
    """When each measurement and each command crosses the link, in control steps.

    ``own_newest[k]`` and ``intruder_newest[sysid][k]`` are the newest measured steps
    that have reached the GCS by step ``k`` (-1: none yet); ``uplink_arrive[s]`` is the
    step at which the command sent at step ``s`` reaches the vehicle;
    ``uplink_bound_steps`` is the uplink delay the GCS plans with (its upper bound,
    thesis Alg. 5).
    """

    own_newest: np.ndarray
    intruder_newest: Mapping[int, np.ndarray]
    uplink_arrive: np.ndarray
    uplink_bound_steps: int

    @classmethod
    def fixed(
        cls, steps: int, uplink_steps: int, downlink_steps: int, sysids: tuple[int, ...]
    ) -> LinkSchedule:
        """Constant delays both ways, nothing lost (the thesis' link). Before the first
        measurement arrives the GCS knows the hovering start (step 0)."""
        k = np.arange(steps)
        newest = np.maximum(k - downlink_steps, 0)
        return cls(
            own_newest=newest,
            intruder_newest=dict.fromkeys(sysids, newest),
            uplink_arrive=k + uplink_steps,
            uplink_bound_steps=uplink_steps,
        )


def flown_noise_m(mission: MissionConfig) -> float:
    """The intruder-position noise an offline run flies by default, m: the bound the
    delayed-output estimator assumes (the matching pair), 0 for the estimators that assume
    exact states."""
    return mission.position_noise_m if mission.estimator == "delayed_output" else 0.0


def with_position_noise(
    states: Mapping[int, np.ndarray], radius_m: float, rng: np.random.Generator
) -> dict[int, np.ndarray]:
    r"""Every intruder's state with its position measured through noise uniform in the
    ball of radius ``radius_m`` (thesis Alg. 2's output :math:`z_k = H x_k + v_k`,
    :math:`v_k \in V`; :func:`vehicle_sim.noise.uniform_in_ball`, as the simulator's
    ``SIM_POS_NOISE``); the velocity columns are kept (the delayed-output estimator reads
    only the position). Sysids in sorted order draw from ``rng`` in turn."""
    out: dict[int, np.ndarray] = {}
    for sid in sorted(states):
        noisy = np.array(states[sid], dtype=float)
        noisy[:, :3] += uniform_in_ball(rng, radius_m, noisy.shape[0])
        out[sid] = noisy
    return out


class OfflinePlant(Protocol):
    """What flies the commands in an offline loop."""

    def measure(self) -> np.ndarray:
        """The state the GCS measures of the controlled drone now, (nx,)."""
        ...

    def command(self, out: StepOutput) -> None:
        """A command (the step output it was sent with) reaches the vehicle now."""
        ...

    def fly_step(self) -> None:
        """Fly one control step."""
        ...


@dataclass(frozen=True, kw_only=True)
class OfflineRun:
    """What one offline loop flew and counted."""

    tally: StepTally
    measured: np.ndarray
    """The controlled drone's measured state at steps 0..``steps_run``, (steps_run + 1, nx)."""
    steps_run: int
    reached_step: int | None
    """The step after which the drone was within the goal tolerance (None: not reached,
    or not asked to stop there)."""


def fly_offline(
    core: MissionCore,
    plant: OfflinePlant,
    link: LinkSchedule,
    intruder_states: Mapping[int, np.ndarray],
    *,
    steps: int,
    stop_at_goal: bool,
    on_step: Callable[[int, StepOutput], None] | None = None,
    intruder_measured: Mapping[int, np.ndarray] | None = None,
) -> OfflineRun:
    """Fly ``steps`` control steps of ``core`` against intruders of known true state.

    Parameters
    ----------
    core : MissionCore
    plant : OfflinePlant
    link : LinkSchedule
        Covers at least ``steps`` steps.
    intruder_states : mapping of sysid to ndarray, shape (n, 6)
        Every intruder's true state on the step grid from step 0; ``n`` covers every
        step a predicted set is checked at (``steps`` + uplink bound + horizon).
    stop_at_goal : bool
        End the loop at the first step that ends within the goal tolerance.
    on_step : callable(k, out), optional
        Called with every step's output (plots).
    intruder_measured : mapping of sysid to ndarray, shape (n, 6), optional
        What the GCS measures of each intruder (e.g. the true state with position noise,
        :func:`vehicle_sim.noise.uniform_in_ball`); default the true state. The predicted
        sets are always checked against ``intruder_states``.

    Notes
    -----
    The GCS waits (the drone hovers) until it has an own and every intruder's
    measurement; it then calls :meth:`MissionCore.step` every step, keeping the sent
    commands the uplink compensation needs (:class:`gcs.core.compensation.CommandHistory`).
    """
    tally = StepTally.of(intruder_states)
    measured_states = intruder_states if intruder_measured is None else intruder_measured
    goal = np.asarray(core.config.goal_ned_m, dtype=float)
    tau_u = link.uplink_bound_steps
    arrive = np.array(link.uplink_arrive[:steps], dtype=np.int64)
    sent: dict[int, StepOutput] = {}
    measured = [plant.measure()]
    history = CommandHistory()
    applied = -1  # send step of the command being flown (-1: none yet, hover)
    reached: int | None = None
    k = 0
    for k in range(steps):
        mo = int(link.own_newest[k])
        mi = {sid: int(newest[k]) for sid, newest in link.intruder_newest.items()}
        if mo >= 0 and min(mi.values()) >= 0:
            own = OwnMeasurement(state=measured[mo], step=mo)
            meas = [
                IntruderMeasurement(
                    sysid=sid,
                    state=measured_states[sid][m],
                    step=m,
                    history_pos_ned_m=measured_states[sid][: m + 1, :3],
                )
                for sid, m in mi.items()
            ]
            out = core.step(k, own, meas, history, tau_u)
            history = history.append(SentCommand(send_step=k, u=out.u)).prune(mo, tau_u)
            sent[k] = out
            tally.count(out, lambda sid, at: intruder_states[sid][at, :3])
            if on_step is not None:
                on_step(k, out)
        else:
            arrive[k] = _NEVER
        arrived = np.flatnonzero(arrive[: k + 1] <= k)
        if arrived.size and int(arrived.max()) > applied:
            applied = int(arrived.max())
            plant.command(sent[applied])
        plant.fly_step()
        measured.append(plant.measure())
        if stop_at_goal and (
            float(np.linalg.norm(measured[-1][POS] - goal)) <= core.config.goal_tolerance_m
        ):
            reached = k + 1
            break
    return OfflineRun(
        tally=tally, measured=np.array(measured), steps_run=k + 1, reached_step=reached
    )

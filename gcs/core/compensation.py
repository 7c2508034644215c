r"""Own-vehicle delay compensation: predict the controlled drone to when the next command acts.

ARCHITECTURE.md "Delay compensation", thesis §3.2 (uplink delay :math:`\tau_u`,
downlink delay :math:`\tau_d`, Algorithm 5). On the GCS's step grid:

* at step :math:`k` the newest own measurement is the exact state
  :math:`x(m)` of step :math:`m = k - \tau_d`;
* a command sent at step :math:`j` takes effect at step :math:`j + \tau_u` and
  is held (zero-order hold): the input applied during step :math:`s` is the
  newest command (largest send step) whose effect step is :math:`\le s`; before
  any command has taken effect the input is ``u_default`` (default zero: hover
  for the quadrotor's thrust-deviation input, no acceleration for the double
  integrator);
* the MPC started at :math:`k` plans from :math:`x(k + \tau_u)`, the instant
  its first input takes effect, so the state is propagated through the
  commands still in flight,

.. math::

    x(s + 1) = A\,x(s) + B\,u(s), \qquad s = m, \dots, k + \tau_u - 1

(thesis Eq. 3.15 without disturbance). Delays are whole steps and may change
from call to call (they are the planning upper bounds: configured values raised
by what the link measures); the uplink delay passed to a call is assumed for
every command in flight.

Pure and sans-I/O: steps are integers, commands are values.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from itertools import pairwise

import numpy as np

from gcs.validation import as_finite_array


@dataclass(frozen=True, kw_only=True)
class SentCommand:
    """A command the GCS sent: its send step and the input vector.

    Attributes
    ----------
    send_step : int
        GCS step at which it was sent.
    u : ndarray, shape (nu,)
        The input (model units, e.g. thrust deviation N and torques N m).
    """

    send_step: int
    u: np.ndarray

    def __post_init__(self) -> None:
        if not isinstance(self.send_step, int | np.integer):
            raise ValueError(f"SentCommand.send_step must be an int, got {self.send_step!r}")
        object.__setattr__(self, "send_step", int(self.send_step))
        u = as_finite_array(self.u, "SentCommand.u", ndim=1).copy()
        u.flags.writeable = False
        object.__setattr__(self, "u", u)


@dataclass(frozen=True, kw_only=True)
class CommandHistory:
    """The commands that can still matter, oldest first (an immutable value).

    :meth:`append` and :meth:`prune` return new values. Keeping at most
    ``max_len`` commands bounds memory when nothing prunes; prune with the
    largest uplink delay you may still plan with.
    """

    commands: tuple[SentCommand, ...] = ()
    max_len: int = 256

    def __post_init__(self) -> None:
        if not (isinstance(self.max_len, int) and self.max_len >= 1):
            raise ValueError(f"CommandHistory.max_len must be an int >= 1, got {self.max_len!r}")
        steps = [c.send_step for c in self.commands]
        if any(b <= a for a, b in pairwise(steps)):
            raise ValueError("CommandHistory.commands must have strictly increasing send_step")

    def append(self, command: SentCommand) -> CommandHistory:
        """A history with ``command`` added (its send step must be the newest)."""
        if self.commands and command.send_step <= self.commands[-1].send_step:
            raise ValueError(
                f"send_step {command.send_step} is not after the newest "
                f"{self.commands[-1].send_step}"
            )
        kept = (*self.commands, command)[-self.max_len :]
        return CommandHistory(commands=kept, max_len=self.max_len)

    def prune(self, meas_step: int, tau_u_max_steps: int) -> CommandHistory:
        """Drop the commands that cannot affect any prediction from ``meas_step`` on.

        ``meas_step`` must be the *oldest* measurement step any later call may
        still use (e.g. ``k - tau_d_max``: measurement ages vary), and
        ``tau_u_max_steps`` the largest uplink delay. The newest command with
        ``send_step + tau_u_max_steps <= meas_step`` is then applied at
        ``meas_step`` under every delay up to the bound; older ones are superseded.
        """
        _check_steps(tau_u_max_steps, "tau_u_max_steps")
        effective = [
            i for i, c in enumerate(self.commands) if c.send_step + tau_u_max_steps <= meas_step
        ]
        start = effective[-1] if effective else 0
        return CommandHistory(commands=self.commands[start:], max_len=self.max_len)


def applied_input(
    commands: Sequence[SentCommand], step: int, tau_u_steps: int, u_default: np.ndarray
) -> np.ndarray:
    """The input applied during ``step``: newest command with ``send_step + tau_u <= step``.

    Parameters
    ----------
    commands : sequence of SentCommand, any order
    step : int
    tau_u_steps : int
        Uplink delay, steps, >= 0.
    u_default : ndarray, shape (nu,)
        Input before any command has taken effect.

    Returns
    -------
    ndarray, shape (nu,)
    """
    best: SentCommand | None = None
    for c in commands:
        if c.send_step + tau_u_steps <= step and (best is None or c.send_step > best.send_step):
            best = c
    return u_default if best is None else best.u


def predict_own_state(
    a: np.ndarray,
    b: np.ndarray,
    x_meas: np.ndarray,
    meas_step: int,
    commands_in_flight: Sequence[SentCommand] | CommandHistory,
    tau_u_steps: int,
    target_step: int,
    u_default: np.ndarray | None = None,
) -> np.ndarray:
    r"""Propagate the own measured state through the commands in flight to ``target_step``.

    :math:`x(s+1) = A x(s) + B u(s)` for :math:`s = m..t-1`, with
    :math:`u(s)` from :func:`applied_input` (zero-order hold, uplink delay
    :math:`\tau_u`). Call with ``target_step = k + tau_u`` at GCS step k.

    Parameters
    ----------
    a : ndarray, shape (nx, nx)
    b : ndarray, shape (nx, nu)
    x_meas : ndarray, shape (nx,)
        Measured state of step ``meas_step`` (= k - tau_d).
    meas_step : int
    commands_in_flight : sequence of SentCommand or CommandHistory
        Every command sent that may apply at or after ``meas_step``
        (older ones are harmless).
    tau_u_steps : int
        Uplink delay, steps, >= 0.
    target_step : int
        Step to predict to, >= ``meas_step``.
    u_default : ndarray, shape (nu,), optional
        Input before any command acts (default zeros).

    Returns
    -------
    ndarray, shape (nx,)
        Predicted state at ``target_step``.
    """
    a = as_finite_array(a, "a", ndim=2)
    b = as_finite_array(b, "b", ndim=2)
    x = as_finite_array(x_meas, "x_meas", ndim=1).copy()
    nx, nu = b.shape
    if a.shape != (nx, nx) or x.shape != (nx,):
        raise ValueError(f"shapes do not match: a {a.shape}, b {b.shape}, x_meas {x.shape}")
    _check_steps(tau_u_steps, "tau_u_steps")
    if int(target_step) < int(meas_step):
        raise ValueError(f"target_step {target_step} is before meas_step {meas_step}")
    u0 = np.zeros(nu) if u_default is None else as_finite_array(u_default, "u_default", ndim=1)
    if u0.shape != (nu,):
        raise ValueError(f"u_default must have shape ({nu},), got {u0.shape}")
    cmds = (
        commands_in_flight.commands
        if isinstance(commands_in_flight, CommandHistory)
        else tuple(commands_in_flight)
    )
    for c in cmds:
        if c.u.shape != (nu,):
            raise ValueError(f"command u must have shape ({nu},), got {c.u.shape}")
    for s in range(int(meas_step), int(target_step)):
        x = a @ x + b @ applied_input(cmds, s, tau_u_steps, u0)
    return x


def _check_steps(value: int, name: str) -> None:
    if not (isinstance(value, int | np.integer) and value >= 0):
        raise ValueError(f"{name} must be an int >= 0, got {value!r}")

r"""Avoidance and tracking MPC (thesis problem 3.10) on one persistent Clarabel solver.

Modules: :mod:`~gcs.core.mpc.config` (:class:`MPCConfig`), :mod:`~gcs.core.mpc.results`
(:class:`MPCResult`, :class:`MPCStatus`, :class:`Setpoint`, :class:`QPData`),
:mod:`~gcs.core.mpc.form` (the condensed QP, ``CondensedQP``),
:mod:`~gcs.core.mpc.free_chain` (chains solved outside the QP),
:mod:`~gcs.core.mpc.fallback` (brake, hold, escape) and
:mod:`~gcs.core.mpc.controller` (:class:`LinearMPC`, :class:`AvoidanceMPC`,
:class:`TrackingMPC`); the public names are imported here.

The problem solved every control step (thesis Eqs. 3.5-3.10, ARCHITECTURE.md "MPC"):

.. math::

    \min_{x, u}\ \sum_{i=0}^{N-1} (x_i - x^r_i)^\top Q (x_i - x^r_i)
        + (u_i - u^r_i)^\top R (u_i - u^r_i)
        + (x_N - x^r_N)^\top Q_N (x_N - x^r_N)                 \quad (3.9)

    \text{s.t.}\ x_0 = \hat x_0, \quad x_{i+1} = A x_i + B u_i \quad (3.5),
    \quad \underline x \le x_i \le \overline x\ (i = 1..N),
    \quad \underline u \le u_i \le \overline u\ (i = 0..N-1) \quad (3.6),
    \quad a_{j,k}^\top p_j \ge b_{j,k}\ (j = 1..N,\ k = 1..K)

with :math:`p_j` the position block of :math:`x_j` and the half-spaces of
:mod:`gcs.core.safety` (thesis Algorithms 3-5, :math:`h_k`). The terminal weight
:math:`Q_N` defaults to the solution of the discrete algebraic Riccati equation
for :math:`(A, B, Q, R)`, the infinite-horizon cost-to-go of the unconstrained
LQR (Rawlings, Mayne & Diehl 2017, §2.5); the thesis leaves :math:`Q_N` open.

Form: partial condensing (Axehill 2015, "Controlling the level of sparsity in MPC",
Systems & Control Letters 76; Frison et al. 2016). The horizon is cut into blocks of
:attr:`MPCConfig.condense_block_steps` = M steps. Inside a block the dynamics (3.5) are
substituted, so each state is an affine expression :math:`x_j = E_j z + F_j \hat x_0`;
the states at the block boundaries stay variables, and their dynamics become equality
rows. The variables are, for M = 4,
:math:`z = [u_0..u_3, x_4, u_4..u_7, x_8, \dots, u_{N-1}]`; M = 1 is the sparse form
(every state a variable), M >= N full condensing (inputs only). :math:`x_0` is data, never
a variable: it enters the right-hand sides (:math:`F_j \hat x_0`) and :math:`q`. Clarabel
solves :math:`\min \tfrac12 z^\top P z + q^\top z` s.t. :math:`A z + s = b`,
:math:`s \in \mathcal K`, with :math:`P = \sigma(\sum_j E_j^\top Q_j E_j + \sum_i
G_i^\top R G_i)` and :math:`q = \sigma(\sum_j E_j^\top Q_j (F_j \hat x_0 - x^r_j) - \sum_i
G_i^\top R u^r_i)` (:math:`G_i` picks :math:`u_i` from z, :math:`\sigma` =
:attr:`MPCConfig.cost_scale`): (3.9) times :math:`\sigma` minus a constant, the same
minimiser. Cones: one zero cone for the boundary dynamics, one non-negative cone for the
boxes (two rows per *bounded* quantity: inputs, speed, tilt, body rates; position and yaw
are free and have no rows at all; input rows implied by the rate boxes are left out, see
``CondensedQP._implied_inputs``) and the :math:`N K` half-space rows
:math:`-a^\top E^p_j z + s = -b + a^\top F^p_j \hat x_0`. With the hover model the
axes decouple (x: north, pitch, pitch rate, pitch torque; y; z: down, thrust; yaw), so a
block's expressions stay sparse. The yaw chain touches no half-space and nothing else,
so it is solved exactly on its own (``FreeChainQP``: closed form, or non-negative least
squares when its bounds bind) and is not in the conic QP at all. For the 12-state model
at N = 20 the QP has 100 variables and 384 rows, against 320 and 740 in the sparse form
with every chain in it (``tests/gcs/core/test_mpc.py`` checks these sizes). Clarabel's
time per iteration grows with the size and fill of its KKT system, so fewer rows and
variables is the main lever besides fewer iterations.

Persistence. The solver is built once, with the full sparsity pattern, in
the constructor (``presolve_enable = False``, ``input_sparse_dropzeros =
False``, every bound finite, every half-space coefficient a structural
nonzero). Each :meth:`LinearMPC.solve` writes only :math:`x_0`, the reference
(:math:`q`), the half-space coefficients (at precomputed positions of the CSC
data array) and offsets (:math:`b`) into preallocated arrays and calls
``solver.update(q=..., A=..., b=...)`` then ``solver.solve()``. Clarabel is an
interior-point method and has no warm start; what persistence saves is the
setup, equilibration and symbolic factorisation.

Status. Every call returns an :class:`MPCResult`. Only ``SOLVED`` (and
``ALMOST_SOLVED``, Clarabel's "reduced tolerances met", accepted only when the
returned plan satisfies every constraint to :attr:`MPCConfig.accept_violation`)
carry the optimiser's plan. Anything else -- infeasible, time or iteration
limit, numerical trouble, or the tracking controller's "stop" -- carries a
freshly computed braking/hold plan (thesis Algorithms 3-4 print "stop"), with
``fallback=True`` and a reason; never an exception, never a stale plan.
"""

from gcs.core.mpc.config import (
    LIVE_TIME_LIMIT_S,
    SOLVERS,
    TERMINAL_SETS,
    ModelName,
    MPCConfig,
    SolverName,
    TerminalSet,
)
from gcs.core.mpc.controller import AvoidanceMPC, LinearMPC, TrackingMPC
from gcs.core.mpc.results import MPCResult, MPCStatus, QPData, Setpoint

__all__ = [
    "LIVE_TIME_LIMIT_S",
    "SOLVERS",
    "TERMINAL_SETS",
    "AvoidanceMPC",
    "LinearMPC",
    "MPCConfig",
    "MPCResult",
    "MPCStatus",
    "ModelName",
    "QPData",
    "Setpoint",
    "SolverName",
    "TerminalSet",
    "TrackingMPC",
]

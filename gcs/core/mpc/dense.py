r"""Problem 3.10 fully condensed in DAQP's form, and one warm-started DAQP workspace on it.

DAQP (Arnström, Bemporad & Axehill 2022, "A dual active-set solver for embedded
quadratic programming using recursive LDL' updates", IEEE TAC 67(8)) solves

.. math:: \min_z \tfrac12 z^\top H z + f^\top z \quad \text{s.t.}\quad
    \underline z \le z \le \overline z,\quad \underline d \le C z \le \overline d

with dense H and C. It suits the fully condensed form (:class:`CondensedQP` with
``condense_block_steps = N``): z holds the inputs :math:`u_0..u_{N-1}` only, so H is
small and positive definite (:math:`R \succ 0`), the input boxes (Eq. 3.6) are its simple
bounds, each state box (:math:`x_j = E_j z + F_j \hat x_0`, Eq. 3.5 substituted) is one
two-sided row, each half-space one row with no lower bound, and the terminal equalities
(Eq. 3.7, ``terminal="stop"``) rows of equal bounds. :class:`DenseQP` takes everything
from a staged :class:`CondensedQP` -- the same H (its :math:`P`), f (its :math:`q`), rows
and right-hand sides, the braking envelope included -- and gathers it into DAQP's arrays
with precomputed index maps, so both solvers solve one problem. The difference: DAQP
bounds every input at every step, where the conic form leaves out the input rows the rate
boxes imply (``CondensedQP._implied_inputs``); implied rows change no minimiser.

The least-distance form, done once. DAQP works on the least-distance problem of the QP
(Arnström et al. 2022, §3): with :math:`H = L L^\top` (Cholesky) and :math:`w = L^\top z`,

.. math:: \min_w \tfrac12 w^\top w + (L^{-1} f)^\top w \quad\text{s.t.}\quad
    \underline d \le M w \le \overline d, \qquad M = \begin{bmatrix} I \\ C
    \end{bmatrix} L^{-\top},

and builds :math:`M` again from C whenever C changes -- every step here, for the
half-space rows, :math:`O(m n^2)`: 0.15 ms of a 0.2 ms step at N = 20, 0.44 ms at N = 30.
Only those rows change, and each is a combination of three fixed rows:
:math:`-a^\top E^p_j L^{-\top} = -a^\top G_j` with :math:`G_j = (L^{-1} E^{p\top}_j)^\top`
(3 x n, by a triangular solve at construction). So :class:`DenseQP` hands DAQP the
least-distance problem itself (H = I, so DAQP's own transform is the identity), writes only
the N K half-space rows of M each step (:math:`O(N K n)`), and maps back
:math:`z = L^{-\top} w` (one triangular solve). The bounds of z become the first n rows of M.

Warm start. A dual active-set method starts from a guess of the constraints that hold
with equality at the optimum; a receding-horizon MPC solves nearly the same problem every
step, so last step's active set is a good guess (Arnström et al. 2022, §6; Ferreau, Bock &
Diehl 2008, "An online active set strategy to overcome the limitations of explicit MPC",
IJRNC 18(8)). Two guesses are offered (:attr:`MPCConfig.daqp_warm_start`): ``"previous"``
keeps DAQP's working set of the last solve as it is (nothing written); ``"shifted"``
moves it one step earlier -- the constraint of plan step j takes the activity its
counterpart at step j + 1 had, the last step starts inactive -- which is the textbook
receding-horizon shift. After a solve that was not optimal the next one starts cold.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from dataclasses import dataclass

import daqp
import numpy as np
from scipy.linalg.blas import dtrsv

from gcs.core.mpc.config import WarmStart
from gcs.core.mpc.form import CondensedQP
from gcs.core.safety import HalfSpaces

DAQP_INF = 1e30
"""DAQP's infinity: a bound at or beyond it is no bound."""

_ACTIVE, _LOWER, _IMMUTABLE = 1, 2, 4
"""Bits of DAQP's constraint ``sense``: in the working set, at its lower bound, fixed
there (an equality is ACTIVE | IMMUTABLE)."""

DAQP_EXIT: dict[int, str] = {
    1: "optimal",
    2: "soft optimal",
    -1: "infeasible",
    -2: "cycling",
    -3: "unbounded",
    -4: "iteration limit",
    -5: "nonconvex",
    -6: "overdetermined initial active set",
    -7: "time limit",
    -8: "unsupported problem",
}
"""DAQP's exit flags in words (any other flag is named by its number)."""


@dataclass(frozen=True)
class DaqpOutcome:
    """One DAQP solve: whether it is optimal, the minimiser, and what DAQP reported."""

    optimal: bool
    z: np.ndarray
    iterations: int
    solve_time_s: float
    reason: str


class DenseQP:
    r"""The fully condensed problem 3.10 as DAQP's least-distance problem, and a persistent
    DAQP workspace (module docstring).

    Parameters
    ----------
    form : CondensedQP
        Built with ``condense_block_steps >= N`` (no state among the variables); it
        stages every step (:meth:`stage`) and DAQP's data is gathered from it.

    Attributes
    ----------
    n_var : int
        Variables (the QP's inputs over the horizon).
    n_rows : int
        Rows of M: the bounds of z, the terminal equalities, one per state box of every
        step, the N K half-spaces.
    """

    def __init__(self, form: CondensedQP) -> None:
        cfg = form.config
        n_h, k = cfg.horizon_steps, cfg.n_intruders
        n_in = form._qp_inputs.size
        if form.n_var != n_h * n_in:
            raise ValueError("DenseQP needs the fully condensed form (condense_block_steps >= N)")
        self.form = form
        self.n_var = n = form.n_var
        n_eq = form._n_eq
        nb = form.box_rows.shape[1] // 2
        hi_rows, lo_rows = form.box_rows[:, :nb].ravel(), form.box_rows[:, nb:].ravel()
        eq_rows = np.arange(n_eq)
        # rows of M in order: bounds of z, equalities, state boxes (by step), half-spaces
        # (by step, K each); the rows of C they come from, in the staged conic form
        fixed_rows = np.concatenate([eq_rows, hi_rows])
        p_up = form._P.toarray()
        h = p_up + np.triu(p_up, 1).T
        self._chol = np.asfortranarray(np.linalg.cholesky(h))  # H = L L'
        c_fixed = form._A[fixed_rows].toarray()
        x_rows = np.vstack([np.eye(n), c_fixed])  # rows over z that never change
        m_fixed = self._solve_lower(x_rows.T).T  # X L^{-T}
        nx = form.nx
        e_pos = form._e_all.reshape(n_h + 1, nx, n)[1:, :3, :]  # E^p_j, j = 1..N
        self._g = np.stack([self._solve_lower(e_pos[j].T).T for j in range(n_h)])  # (N, 3, n)
        self._hs0 = m_fixed.shape[0]
        self.n_rows = self._hs0 + n_h * k
        self._m = np.zeros((self.n_rows, n))
        self._m[: self._hs0] = m_fixed
        self._m_hs = self._m[self._hs0 :].reshape(n_h, k, n)  # a view: writes land in M
        # bounds: of z (constant), then from the staged b: upper b, lower -b (boxes) or b
        # (equalities); half-spaces have no lower bound
        qu = form._qp_inputs
        self._bu = np.empty(self.n_rows)
        self._bl = np.empty(self.n_rows)
        self._bu[:n] = np.tile(form.u_hi[qu], n_h)
        self._bl[:n] = np.tile(form.u_lo[qu], n_h)
        self._upper_src = np.concatenate([fixed_rows, np.arange(form._hs_row0, form.n_con)])
        self._lower_src = np.concatenate([eq_rows, lo_rows])
        self._lower_sign = np.concatenate([np.ones(n_eq), -np.ones(lo_rows.size)])
        self._lower_buf = np.empty(self._lower_src.size)
        self._lower_slice = slice(n, n + self._lower_src.size)
        self._bl[self._hs0 :] = -DAQP_INF
        self._f_w = np.empty(n)
        # sense: equalities fixed; the shift source of every other row (module docstring):
        # the same kind of row one plan step later; rows of the last step start inactive
        self._sense_cold = np.zeros(self.n_rows, dtype=np.int32)
        self._sense_cold[n : n + n_eq] = _ACTIVE | _IMMUTABLE
        kinds = ((n_in, n_h), (0, n_eq), (nb, n_h), (k, n_h))  # (rows per step, steps)
        per_step = np.concatenate([np.full(a * b if a else b, a) for a, b in kinds])
        step = np.concatenate(
            [np.repeat(np.arange(b), a) if a else np.full(b, n_h) for a, b in kinds]
        )
        movable = step < n_h - 1
        self._shift_dst = np.flatnonzero(movable)
        self._shift_src = self._shift_dst + per_step[movable]
        self._sense = self._sense_cold.copy()
        self._warm: WarmStart = cfg.daqp_warm_start
        self._start_cold = True
        self._lam = np.zeros(self.n_rows)
        self._setup()

    def copy(self) -> DenseQP:
        """An independent workspace for the same QP (another controller's): the
        factorisation and fixed rows shared, the form (:meth:`CondensedQP.copy`), the
        arrays a step writes and the DAQP model new, starting cold as after
        :meth:`__init__`."""
        new = copy.copy(self)
        new.form = self.form.copy()
        new._m = self._m.copy()
        new._m_hs = new._m[self._hs0 :].reshape(self._m_hs.shape)
        new._bu = self._bu.copy()
        new._bl = self._bl.copy()
        new._lower_buf = self._lower_buf.copy()
        new._f_w = self._f_w.copy()
        new._sense = self._sense_cold.copy()
        new._start_cold = True
        new._lam = np.zeros(self.n_rows)
        new._setup()
        return new

    def _setup(self) -> None:
        """A DAQP model on the gathered arrays, with the config's settings."""
        cfg = self.form.config
        self._model = daqp.Model()
        self._gather()
        flag, _ = self._model.setup(
            np.eye(self.n_var), self._f_w, self._m, self._bu, self._bl, self._sense_cold.copy()
        )
        if flag < 0:
            raise RuntimeError(f"DAQP setup failed (exit flag {flag})")
        limit = cfg.time_limit_s
        self._model.settings = {
            "primal_tol": cfg.daqp_primal_tol,
            "iter_limit": cfg.daqp_iter_limit,
            "time_limit": 0.0 if limit is None else float(limit),
        }

    def _solve_lower(self, rhs: np.ndarray) -> np.ndarray:
        """L^{-1} rhs for a matrix rhs (construction only)."""
        return np.linalg.solve(self._chol, rhs)

    def _gather(self) -> None:
        """Write the staged step into DAQP's arrays: the half-space rows of M, the
        right-hand sides, and the linear cost :math:`L^{-1} f` (module docstring)."""
        form = self.form
        np.matmul(form._normals, self._g, out=self._m_hs)  # a' G_j, (N, K, n)
        np.negative(self._m_hs, out=self._m_hs)
        b = form._b
        np.take(b, self._upper_src, out=self._bu[self.n_var :])
        np.take(b, self._lower_src, out=self._lower_buf)
        np.multiply(self._lower_buf, self._lower_sign, out=self._bl[self._lower_slice])
        np.copyto(self._f_w, form._q)
        dtrsv(self._chol, self._f_w, lower=1, overwrite_x=1)  # L^{-1} f, in place

    def stage(
        self,
        x0: np.ndarray,
        x_ref: np.ndarray,
        u_ref: np.ndarray | None,
        halfspaces: Sequence[HalfSpaces | None],
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """Stage one step (:meth:`CondensedQP.stage`) and gather it into DAQP's arrays;
        returns what :meth:`CondensedQP.stage` returns."""
        out = self.form.stage(x0, x_ref, u_ref, halfspaces)
        self._gather()
        return out

    def _warm_sense(self) -> np.ndarray | None:
        """The working set to start from: None keeps DAQP's own (``"previous"``)."""
        if self._start_cold:
            return self._sense_cold.copy()
        if self._warm == "previous":
            return None
        sense = self._sense
        sense[:] = self._sense_cold
        lam_src = self._lam[self._shift_src]
        active = lam_src != 0.0
        dst = self._shift_dst[active]
        # a negative multiplier is a lower bound's (DAQP's sign convention)
        sense[dst] = np.where(lam_src[active] < 0.0, _ACTIVE | _LOWER, _ACTIVE)
        return sense

    def solve(self) -> DaqpOutcome:
        """Solve the staged step, warm-started (module docstring); z = L^{-T} w."""
        sense = self._warm_sense()
        if sense is None:
            self._model.update(f=self._f_w, A=self._m, bupper=self._bu, blower=self._bl)
        else:
            self._model.update(
                f=self._f_w, A=self._m, bupper=self._bu, blower=self._bl, sense=sense
            )
        w, _, flag, info = self._model.solve()
        optimal = flag == 1
        self._start_cold = not optimal
        if optimal:
            self._lam[:] = info["lam"]
        z = dtrsv(self._chol, np.asarray(w, dtype=float), lower=1, trans=1)
        return DaqpOutcome(
            optimal=optimal,
            z=z,
            iterations=int(info["iterations"]),
            solve_time_s=float(info["solve_time"]),
            reason=DAQP_EXIT.get(int(flag), f"exit flag {int(flag)}"),
        )

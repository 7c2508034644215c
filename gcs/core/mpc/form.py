r"""The partially condensed conic QP of problem 3.10, built once and staged every step.

:class:`CondensedQP` holds the data Clarabel is given (package docstring, "Form"):
:math:`P`, the sparsity pattern of :math:`A` with the positions of the half-space
coefficients in its CSC data, and the parts of :math:`q` and :math:`b` that the
initial state, the reference and the half-spaces change. :meth:`CondensedQP.stage`
writes one step's values into the preallocated arrays; nothing is rebuilt.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from dataclasses import dataclass, field

import clarabel
import numpy as np
import scipy.sparse as sp

from gcs.core.models import POS, VEL
from gcs.core.mpc.config import MPCConfig
from gcs.core.mpc.results import QPData
from gcs.core.safety import HalfSpaces
from gcs.validation import as_finite_array

INACTIVE_NORMAL = np.full(3, 1.0 / np.sqrt(3.0))
"""Normal written into unused half-space rows: all coefficients non-zero."""


def widened_bounds(
    x0_boxed: np.ndarray, hi: np.ndarray, lo: np.ndarray, decay: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Per-step (hi, -lo) bounds (N, nb) widened to the braking envelope.

    ``max(bound, x_0 - decay_j)`` where x_0 lies beyond the bound on that side, the plain
    bound elsewhere (:meth:`MPCConfig.box_envelope`); ``hi`` and ``lo`` are the plain upper
    bounds and negated lower bounds, broadcastable to ``decay`` (N, nb).
    """
    wide_hi = np.where(x0_boxed > hi, np.maximum(hi, x0_boxed - decay), hi)
    wide_lo = np.where(-x0_boxed > lo, np.maximum(lo, -x0_boxed - decay), lo)
    return wide_hi, wide_lo


def broadcast(value: np.ndarray, name: str, shape: tuple[int, int]) -> np.ndarray:
    """``value`` of shape ``shape`` or ``shape[1:]`` as an array of shape ``shape`` (a view)."""
    arr = as_finite_array(value, name)
    if arr.shape == shape[1:]:
        return np.broadcast_to(arr, shape)
    if arr.shape != shape:
        raise ValueError(f"{name} must have shape {shape} or {shape[1:]}, got {arr.shape}")
    return arr


@dataclass
class _RowBlocks:
    """The constraint rows while they are assembled, in order: dense row blocks over z,
    the constant part of b and the x_0 part of b (``b = b_const + b_x0 @ x_0``)."""

    a: list[np.ndarray] = field(default_factory=list)
    b_const: list[np.ndarray] = field(default_factory=list)
    b_x0: list[np.ndarray] = field(default_factory=list)

    def add(self, a: np.ndarray, b_const: np.ndarray, b_x0: np.ndarray) -> None:
        """Rows ``a z <= b_const + b_x0 @ x_0`` (or ``=``), (r, n_var), (r,), (r, nx)."""
        self.a.append(a)
        self.b_const.append(b_const)
        self.b_x0.append(b_x0)

    @property
    def n_rows(self) -> int:
        """Rows added so far."""
        return sum(blk.shape[0] for blk in self.a)


class CondensedQP:
    r"""The partially condensed QP (package docstring, "Form") of one controller.

    Every state is an affine expression of the variables z and of x_0,
    :math:`x_j = E_j z + F_j x_0` (:math:`E_0 = 0, F_0 = I`): inside a block
    :math:`x_{j+1} = A x_j + B u_j` is substituted (Eq. 3.5), at a block boundary
    the state is a variable and the substituted expression becomes equality rows.

    Parameters
    ----------
    config : MPCConfig
    a, b : ndarray, shapes (nx, nx) and (nx, nu)
        The discrete model.
    q, r, q_n : ndarray
        Stage, input and terminal weights (q_n with rounding residue removed).
    qp_states, qp_inputs : ndarray of int
        The states and inputs in the QP (the decoupled free chains' are not).

    Attributes
    ----------
    n_var, n_con : int
        Variables and rows of the QP.
    implied_input_rows : ndarray of int
        Inputs whose bound rows at steps 1..N-1 the rate boxes imply (left out).
    box_rows : ndarray of int, shape (N, 2 nb)
        Rows of the state boxes of steps 1..N in b: [hi rows, -lo rows].
    box_bounds : ndarray, shape (N, 2 nb)
        Their plain bounds, before the x_0 terms and any widening.
    b_x0 : ndarray, shape (n_con, nx)
        The x_0 part of b: b = constant + b_x0 @ x_0 (+ widening).
    """

    def __init__(
        self,
        config: MPCConfig,
        a: np.ndarray,
        b: np.ndarray,
        q: np.ndarray,
        r: np.ndarray,
        q_n: np.ndarray,
        qp_states: np.ndarray,
        qp_inputs: np.ndarray,
    ) -> None:
        self.config = config
        self.A, self.B, self.Q, self.R, self._q_n_sparse = a, b, q, r, q_n
        self.nx, self.nu = b.shape
        self.x_lo, self.x_hi, self.u_lo, self.u_hi = config.bounds()
        self._qp_states, self._qp_inputs = qp_states, qp_inputs
        n_h, k = config.horizon_steps, config.n_intruders
        e_mat, f_mat, blocks = self._state_expressions(n_h)
        self._cost(e_mat, f_mat, n_h)
        self._box_rows(e_mat, f_mat, blocks, n_h)
        self._halfspace_rows(e_mat, f_mat, blocks, n_h, k)

    def _state_expressions(self, n_h: int) -> tuple[np.ndarray, np.ndarray, _RowBlocks]:
        """The variable layout of z, E_j and F_j (N + 1, nx, ...), and the rows of the
        boundary equalities ``A_eq z = W x_0`` they turn into (the zero cone)."""
        cfg = self.config
        nx = self.nx
        block = min(cfg.block_steps, n_h)
        boundaries = [j for j in range(block, n_h, block)]  # states x_j kept as variables
        # z = [u_0 .. u_{M-1}, x_M, u_M .. u_{2M-1}, x_{2M}, ..., u_{N-1}]
        u_cols = np.empty((n_h, self._qp_inputs.size), dtype=np.int64)
        x_var_cols: dict[int, np.ndarray] = {}
        col = 0
        qu, qs = self._qp_inputs, self._qp_states
        for t in range(n_h):
            u_cols[t] = col + np.arange(qu.size)
            col += qu.size
            if t + 1 in boundaries:
                x_var_cols[t + 1] = col + np.arange(qs.size)
                col += qs.size
        n_var = col
        self.n_var = n_var
        self._u_cols = u_cols
        # affine state expressions, and the boundary equalities they turn into
        e_mat = np.zeros((n_h + 1, nx, n_var))
        f_mat = np.zeros((n_h + 1, nx, nx))
        f_mat[0] = np.eye(nx)
        blocks = _RowBlocks()
        for t in range(n_h):
            e_next = self.A @ e_mat[t]
            e_next[:, u_cols[t]] += self.B[:, qu]
            f_next = self.A @ f_mat[t]
            if t + 1 in x_var_cols:
                sel = np.zeros((qs.size, n_var))
                sel[np.arange(qs.size), x_var_cols[t + 1]] = 1.0
                # x_j - (A x_{j-1} + B u_{j-1}) = (the x_0 part)
                blocks.add(sel - e_next[qs], np.zeros(qs.size), f_next[qs])
                e_next[qs], f_next[qs] = sel, 0.0
            e_mat[t + 1], f_mat[t + 1] = e_next, f_next
        if cfg.terminal == "stop":
            # the terminal set (Eq. 3.7) as equalities: x_N[s] = E_N[s] z + F_N[s] x_0 = 0
            stop = np.intersect1d(cfg.stop_states, qs)
            blocks.add(e_mat[n_h][stop], np.zeros(stop.size), -f_mat[n_h][stop])
        self._e_all = e_mat.reshape((n_h + 1) * nx, n_var)
        self._f_all = f_mat.reshape((n_h + 1) * nx, nx)
        self._n_eq = blocks.n_rows
        return e_mat, f_mat, blocks

    def _cost(self, e_mat: np.ndarray, f_mat: np.ndarray, n_h: int) -> None:
        """P (upper triangle, sigma-scaled) and the x_0 and reference parts of q."""
        nx = self.nx
        qu, qs = self._qp_inputs, self._qp_states
        cfg = self.config
        u_cols = self._u_cols
        n_var = self.n_var
        # cost (Eq. 3.9 x 1/2, times sigma): P = sum_j E_j' Q_j E_j + sum_i G_i' R G_i;
        # q = H_x x_0 - H_r vec(x^r_1..x^r_N) - [R u^r_i at u_i's columns]
        sigma = cfg.cost_scale
        p_dense = np.zeros((n_var, n_var))
        h_x = np.zeros((n_var, nx))
        h_r = np.zeros((n_var, n_h * nx))
        # the QP's share of the cost: the decoupled free chains' rows and columns are out
        q_qp = np.zeros((nx, nx))
        q_qp[np.ix_(qs, qs)] = self.Q[np.ix_(qs, qs)]
        qn_qp = np.zeros((nx, nx))
        qn_qp[np.ix_(qs, qs)] = self._q_n_sparse[np.ix_(qs, qs)]
        r_qp = self.R[np.ix_(qu, qu)]
        self._r_qp = r_qp
        for j in range(1, n_h + 1):
            q_j = q_qp if j < n_h else qn_qp
            eq_j = e_mat[j].T @ q_j
            p_dense += eq_j @ e_mat[j]
            h_x += eq_j @ f_mat[j]
            h_r[:, (j - 1) * nx : j * nx] = eq_j
        for t in range(n_h):
            p_dense[np.ix_(u_cols[t], u_cols[t])] += r_qp
        p_dense = sigma * np.triu(p_dense)
        # exact zeros stay zeros (A, B, Q, R and the cleaned Q_N are chain-block-diagonal);
        # rounding residue below 1e-14 of the largest entry is dropped with them
        p_dense[np.abs(p_dense) <= 1e-14 * np.abs(p_dense).max()] = 0.0
        self._P = sp.csc_matrix(p_dense)
        self._q_x = sigma * h_x
        self._q_r = sigma * h_r

    def _box_rows(self, e_mat: np.ndarray, f_mat: np.ndarray, blocks: _RowBlocks, n_h: int) -> None:
        """The rows of the input boxes and the state boxes, after the equalities (with the
        braking-envelope bookkeeping)."""
        cfg, nx = self.config, self.nx
        qu, qs = self._qp_inputs, self._qp_states
        u_cols, n_var = self._u_cols, self.n_var
        steps = np.arange(n_h)
        # inputs (Eq. 3.6): u_i <= hi, -u_i <= -lo; rows implied by a bounded state
        # that integrates the input alone are left out (see _implied_inputs)
        implied = self._implied_inputs()
        self.implied_input_rows = implied
        for t in range(n_h):
            keep = np.arange(qu.size) if t == 0 else np.flatnonzero(~np.isin(qu, implied))
            g = np.zeros((keep.size, n_var))
            g[np.arange(keep.size), u_cols[t][keep]] = 1.0
            no_x0 = np.zeros((keep.size, nx))
            blocks.add(g, self.u_hi[qu[keep]], no_x0)
            blocks.add(-g, -self.u_lo[qu[keep]], no_x0)
        # states: x_j <= hi, -x_j <= -lo (j = 1..N) for the bounded states only (speed,
        # tilt, rates); position and yaw are free and need no rows
        boxed = np.intersect1d(np.flatnonzero(self.x_hi > self.x_lo), qs)
        r = blocks.n_rows
        xbox_rows: list[np.ndarray] = []
        for j in range(1, n_h + 1):
            e_b, f_b = e_mat[j][boxed], f_mat[j][boxed]
            blocks.add(e_b, self.x_hi[boxed], -f_b)
            blocks.add(-e_b, -self.x_lo[boxed], f_b)
            xbox_rows.append(r + np.arange(2 * boxed.size))
            r += 2 * boxed.size
        # state-box rows (N, 2 nb): [x_hi rows, -x_lo rows] of step j = 1..N, whose
        # bounds _stage widens to the braking envelope when x_0 needs it
        self._boxed = boxed
        self.box_rows = np.array(xbox_rows, dtype=np.int64).reshape(n_h, 2 * boxed.size)
        rate, lag = cfg.box_envelope(boxed)
        self._box_decay = rate[None, :] * np.maximum((steps + 1)[:, None] - lag[None, :], 0.0)
        self._box_hi = np.tile(self.x_hi[boxed], (n_h, 1))
        self._box_lo = np.tile(-self.x_lo[boxed], (n_h, 1))
        self.box_bounds = np.concatenate([self._box_hi, self._box_lo], axis=1)
        sel = np.eye(nx)[boxed]
        self._box_sel = np.vstack([sel, -sel])  # [x_b; -x_b] <= [hi; -lo] at step 1
        self._box_first = self.box_bounds[0]

    def _halfspace_rows(
        self, e_mat: np.ndarray, f_mat: np.ndarray, blocks: _RowBlocks, n_h: int, k: int
    ) -> None:
        """The N K half-space rows (structural coefficients at known CSC positions), the
        sparse A, b, and the cones."""
        cfg, nx, n_var = self.config, self.nx, self.n_var
        steps = np.arange(n_h)
        n_eq = self._n_eq
        r = blocks.n_rows
        # half-spaces -a' p_j <= -b + a' F_j^p x_0 (j = 1..N, K per step): coefficients
        # -a' E_j^p on every column E_j^p touches (structural, also where a has a zero)
        self._hs_row0 = r
        hs_pattern = [
            np.flatnonzero(np.any(e_mat[j][POS] != 0.0, axis=0)) for j in range(1, n_h + 1)
        ]
        a_dense = np.vstack([*blocks.a, np.zeros((n_h * k, n_var))])
        self.n_con = a_dense.shape[0]
        mask = a_dense != 0.0
        for j in range(n_h):
            for kk in range(k):
                mask[r + j * k + kk, hs_pattern[j]] = True
        rows, cols = np.nonzero(mask)
        a_mat = sp.csc_matrix((a_dense[rows, cols], (rows, cols)), shape=a_dense.shape)
        a_mat.sort_indices()
        # CSC positions of the half-space coefficients, with (step, slot) and E_j^p column,
        # in step, slot, column order: CSC data runs by column, then by (sorted) row, so
        # the key column * n_con + row increases along it and one search finds them all
        pairs = [(j, kk) for j in range(n_h) for kk in range(k)]
        sizes = [hs_pattern[j].size for j, _ in pairs]
        hs_step = np.repeat(np.array([j for j, _ in pairs], dtype=np.int64), sizes)
        hs_slot = np.repeat(np.array([kk for _, kk in pairs], dtype=np.int64), sizes)
        hs_col = np.concatenate([hs_pattern[j] for j, _ in pairs] or [np.zeros(0, np.int64)])
        want = hs_col * self.n_con + (r + hs_step * k + hs_slot)
        keys = np.repeat(np.arange(n_var), np.diff(a_mat.indptr)) * self.n_con + a_mat.indices
        hs_idx = np.searchsorted(keys, want)
        if np.any(hs_idx >= keys.size) or np.any(keys[hs_idx % max(keys.size, 1)] != want):
            raise RuntimeError("half-space coefficient not found in the CSC pattern")
        hs_e = e_mat[hs_step + 1, POS, hs_col]  # (count, 3)
        self._A = a_mat
        self._a_data = a_mat.data.copy()
        self._hs_idx = hs_idx.astype(np.int64)
        self._hs_idx_list = self._hs_idx.tolist()
        self._hs_e = hs_e.reshape(-1, 3)
        self._hs_f = f_mat[1:, POS]  # (N, 3, nx)
        # both models' axes decouple, so every column of E_j^p moves one axis only and a
        # coefficient is a single product -a_d E_j[d, c] (flat index into the normals)
        if not np.all(np.count_nonzero(self._hs_e, axis=1) == 1):
            raise RuntimeError("a column of the condensed positions moves more than one axis")
        axis = np.argmax(self._hs_e != 0.0, axis=1)
        slots = hs_step * k + hs_slot
        self._hs_flat = slots * 3 + axis
        self._hs_coef = -self._hs_e[np.arange(axis.size), axis]
        self._normals = np.zeros((n_h, k, 3))
        self._offsets = np.zeros((n_h, k))
        self._b_const = np.concatenate([*blocks.b_const, np.zeros(n_h * k)])
        self.b_x0 = np.vstack([*blocks.b_x0, np.zeros((n_h * k, nx))])
        self._b = self._b_const.copy()
        self._sqrt3_step_times = np.sqrt(3.0) * (steps + 1) * cfg.dt_s
        # entries of b a step changes (x_0 terms, half-space offsets; the state-box rows
        # as well while the braking envelope widens them, and once after)
        x0_rows = np.flatnonzero(np.any(self.b_x0 != 0.0, axis=1))
        self._b_upd_idx = np.union1d(x0_rows, np.arange(self._hs_row0, self.n_con))
        self._b_upd_box = np.union1d(self._b_upd_idx, self.box_rows.ravel())
        self._b_upd = self._b_upd_idx
        self._b_upd_lists = (self._b_upd_idx.tolist(), self._b_upd_box.tolist())
        self._box_widened = False
        self._widen_staged = False
        self._q = np.zeros(n_var)
        self._b[self._hs_row0 :] = -np.repeat(self.inactive_offsets(np.zeros(nx)), k)
        self._a_data[self._hs_idx] = -np.einsum(
            "td,d->t", self._hs_e, INACTIVE_NORMAL
        )  # the construction data: unused rows
        self._A.data[:] = self._a_data
        self._cones = [clarabel.NonnegativeConeT(self.n_con - n_eq)]
        if n_eq:
            self._cones.insert(0, clarabel.ZeroConeT(n_eq))

    def _implied_inputs(self) -> np.ndarray:
        r"""Inputs whose bound rows are implied at steps i >= 1 (indices into u).

        If a bounded state integrates input :math:`u_m` alone, :math:`x_{i+1,s} =
        x_{i,s} + \beta u_{i,m}` (row s of A is :math:`e_s^\top`, row s of B is
        :math:`\beta e_m^\top`), then the state boxes at steps i and i+1 give
        :math:`|u_{i,m}| \le (\overline x_s - \underline x_s)/|\beta|`; when that is
        within the input's bounds, the input rows of steps 1..N-1 can never bind and are
        left out (step 0's stay: :math:`x_0` is data, not boxed). Quadrotor, hover
        model: body rate :math:`\omega_{i+1} = \omega_i + (dt/I) \tau_i` exactly, so the
        roll and pitch torque rows (:math:`2 \omega_{max} I / dt` = 0.29 N m within
        0.41 N m) go; yaw's (0.53 N m, beyond its 0.14 N m) stay. The implication uses
        the plain boxes; the braking envelope (:meth:`MPCConfig.box_envelope`) widens a
        rate box only while :math:`|\omega_0| > \omega_{max}`, and by 4.25 rad/s less per
        step, so with the default airframe it still holds for :math:`|\omega_0| \le`
        9.7 rad/s (at 9 rad/s the problem is already infeasible: step 0's torque, whose
        rows stay, cannot brake the rate into its envelope).
        """
        boxed = self.x_hi > self.x_lo
        out: list[int] = []
        eye = np.eye(self.nx)
        for m in range(self.nu):
            for s in np.flatnonzero(boxed):
                b_row = self.B[s]
                if not np.array_equal(self.A[s], eye[s]) or np.count_nonzero(b_row) != 1:
                    continue
                if b_row[m] == 0.0:
                    continue
                reach = (self.x_hi[s] - self.x_lo[s]) / abs(b_row[m])
                if reach <= self.u_hi[m] and -reach >= self.u_lo[m]:
                    out.append(m)
                    break
        return np.array(out, dtype=np.int64)

    def inactive_offsets(self, x0: np.ndarray) -> np.ndarray:
        """Offsets (N,) making an unused half-space row never active.

        With ``a = (1, 1, 1)/sqrt(3)`` and ``|p_j - p_0|_inf <= reach_j``, where
        ``reach_j = j dt max(v_max, |v_0|_inf) + reach_margin`` bounds the
        distance flown under the speed box (the margin covers the ZOH
        discretisation), ``a^T p_j >= a^T p_0 - sqrt(3) reach_j``; one metre
        lower is never active.
        """
        speed = max(self.config.max_speed_m_s, float(np.max(np.abs(x0[VEL]))))
        base = float(INACTIVE_NORMAL @ x0[POS]) - np.sqrt(3.0) * self.config.reach_margin - 1.0
        return base - self._sqrt3_step_times * speed

    def stage(
        self,
        x0: np.ndarray,
        x_ref: np.ndarray,
        u_ref: np.ndarray | None,
        halfspaces: Sequence[HalfSpaces | None],
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """Validate one step's data and write it into the preallocated q, A data and b.

        Returns x0 (n_x,), x_ref (N + 1, n_x) and u_ref (N, n_u) or None, checked and
        broadcast, for the decoupled chains to stage from.
        """
        n_h, k, nx, nu = self.config.horizon_steps, self.config.n_intruders, self.nx, self.nu
        x0 = as_finite_array(x0, "x0", ndim=1)
        if x0.shape != (nx,):
            raise ValueError(f"x0 must have shape ({nx},), got {x0.shape}")
        x_ref = broadcast(x_ref, "x_ref", (n_h + 1, nx))
        if u_ref is not None:
            u_ref = broadcast(u_ref, "u_ref", (n_h, nu))
        if len(halfspaces) > k:
            raise ValueError(f"got {len(halfspaces)} half-space sets, controller sized for {k}")
        normals, offsets = self._normals, self._offsets
        unused = k - len(halfspaces)
        for kk, hs in enumerate(halfspaces):
            if hs is None:
                unused += 1
                continue
            if hs.n_steps != n_h:
                raise ValueError(f"half-spaces[{kk}] has {hs.n_steps} steps, horizon is {n_h}")
            normals[:, kk] = hs.normals
            offsets[:, kk] = hs.offsets
        if unused:
            inactive = self.inactive_offsets(x0)
            for kk in range(k):
                if kk >= len(halfspaces) or halfspaces[kk] is None:
                    normals[:, kk] = INACTIVE_NORMAL
                    offsets[:, kk] = inactive
        b = self._b
        np.add(self._b_const, self.b_x0 @ x0, out=b)
        # state boxes, widened to the braking envelope where x_0 lies outside them
        # (MPCConfig.box_envelope): max(bound, x_0 - r max(0, j - l)) where x_0 is outside
        # only outside the box: one small product (x_0 inside is the common case)
        widen = bool((self._box_sel @ x0 - self._box_first).max() > 0.0)
        # the solver's copy of the box rows changes only when they are or were widened
        # there (what the solver holds is set by update_args, not by a stage qp_data did)
        self._b_upd = self._b_upd_box if (widen or self._box_widened) else self._b_upd_idx
        self._widen_staged = widen
        if widen:
            xb = x0[self._boxed]
            hi, lo = self._box_hi, self._box_lo
            dec = self._box_decay  # (N, nb)
            wide = np.concatenate(widened_bounds(xb, hi[0], lo[0], dec), axis=1)
            b[self.box_rows] += wide - self.box_bounds
        # half-spaces: -a' E_j^p z <= -b_j + a' F_j^p x_0
        p_free = (self._hs_f @ x0)[:, None, :]  # (N, 1, 3): F_j^p x_0
        b[self._hs_row0 :] = ((normals * p_free).sum(axis=2) - offsets).ravel()
        self._a_data[self._hs_idx] = normals.ravel().take(self._hs_flat) * self._hs_coef
        q = self._q
        np.subtract(self._q_x @ x0, self._q_r @ x_ref[1:].ravel(), out=q)
        if u_ref is not None:
            q[self._u_cols] -= self.config.cost_scale * (u_ref[:, self._qp_inputs] @ self._r_qp)
        return x0, x_ref, u_ref

    def copy(self) -> CondensedQP:
        """An independent form of the same QP, for another controller.

        Everything :meth:`__init__` built is shared (nothing writes it after); the arrays a
        step stages into (q, b, the A data and pattern, the half-space normals and
        offsets) are copied, so staging one form never shows in the other.
        """
        new = copy.copy(self)
        new._q = self._q.copy()
        new._b = self._b.copy()
        new._a_data = self._a_data.copy()
        new._A = self._A.copy()
        new._normals = self._normals.copy()
        new._offsets = self._offsets.copy()
        return new

    @property
    def cones(self) -> list[clarabel.SupportedConeT]:
        """Clarabel's cones: the zero cone of the equalities first, then the inequalities."""
        return list(self._cones)

    def solver_data(self) -> tuple[sp.csc_matrix, np.ndarray, sp.csc_matrix, np.ndarray]:
        """(P, q, A, b) as staged, the arrays a solver is built from."""
        return self._P, self._q, self._A, self._b

    def update_args(self) -> dict[str, object]:
        """Keyword arguments of ``clarabel.DefaultSolver.update`` for the staged step."""
        # Python lists: PyO3 takes them ~3x faster than numpy arrays (0.02 ms a step)
        b_idx = self._b_upd_lists[1] if self._b_upd is self._b_upd_box else self._b_upd_lists[0]
        self._box_widened = self._widen_staged  # what the solver holds after this update
        return {
            "q": self._q.tolist(),
            "A": (self._hs_idx_list, self._a_data[self._hs_idx].tolist()),
            "b": (b_idx, self._b[self._b_upd].tolist()),
        }

    def plan(self, z: np.ndarray, x0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """States (N + 1, nx) and inputs (N, nu) of a solution z; the inputs of the
        decoupled chains are left for them to write."""
        n_h, nx = self.config.horizon_steps, self.nx
        states = (self._e_all @ z + self._f_all @ x0).reshape(n_h + 1, nx)
        states[0] = x0
        inputs = np.empty((n_h, self.nu))
        inputs[:, self._qp_inputs] = z[self._u_cols]
        return states, inputs

    def qp_data(self) -> QPData:
        """The conic QP as staged last (:meth:`stage`): what a solve would pass to Clarabel."""
        a_cur = sp.csc_matrix(
            (self._a_data.copy(), self._A.indices.copy(), self._A.indptr.copy()),
            shape=self._A.shape,
        )
        return QPData(
            p_upper=self._P.copy(),
            q=self._q.copy(),
            a=a_cur,
            b=self._b.copy(),
            n_eq=self._n_eq,
            halfspace_data_index=self._hs_idx.copy(),
            u_offset=0,
            input_index=self._qp_inputs.copy(),
        )

    def max_violation(self, z: np.ndarray) -> float:
        """Largest violation of the staged rows by ``z`` (scaled units of each row)."""
        a_cur = self._A  # its pattern with the staged values (no new matrix a step)
        np.copyto(a_cur.data, self._a_data)
        resid = self._b - a_cur @ z  # = s: zero on equalities, >= 0 on inequalities
        n_eq = self._n_eq
        eq = float(np.max(np.abs(resid[:n_eq]))) if n_eq else 0.0
        return max(eq, max(0.0, -float(np.min(resid[n_eq:]))))

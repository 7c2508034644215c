r"""Chains of problem 3.10 that nothing couples to the rest, solved exactly outside the QP."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import scipy.linalg
import scipy.optimize
import scipy.sparse as sp
import scipy.sparse.csgraph

from gcs.core.models import POS
from gcs.core.mpc.form import widened_bounds

if TYPE_CHECKING:
    from gcs.core.mpc.controller import LinearMPC


def free_chains(
    a_mat: np.ndarray, b_mat: np.ndarray, w_states: np.ndarray, r_mat: np.ndarray
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Groups of states and inputs that nothing couples to the rest and no half-space sees.

    Connected components of the graph with an edge wherever ``A``, ``B``, the state
    weights ``w_states`` (Q + |Q_N|) or ``R`` have a non-zero; a component without a
    position state and with at least one input is returned as (states, inputs). For the
    hover quadrotor that is the yaw chain (yaw, yaw rate; yaw torque).
    """
    nx, nu = b_mat.shape
    adj = np.zeros((nx + nu, nx + nu), dtype=bool)
    adj[:nx, :nx] = (a_mat != 0.0) | (w_states != 0.0)
    adj[:nx, nx:] = b_mat != 0.0
    adj[nx:, nx:] = r_mat != 0.0
    adj |= adj.T
    n_comp, labels = scipy.sparse.csgraph.connected_components(sp.csr_matrix(adj), directed=False)
    out = []
    pos = np.arange(nx)[POS]
    for c in range(n_comp):
        members = np.flatnonzero(labels == c)
        states, inputs = members[members < nx], members[members >= nx] - nx
        if inputs.size and states.size and not np.isin(states, pos).any():
            out.append((states, inputs))
    return out


class FreeChainQP:
    r"""Exact solve of a decoupled chain of problem 3.10 outside the conic QP.

    A chain that neither the dynamics nor the cost nor any half-space couples to the
    other states (:func:`free_chains`; the hover quadrotor's yaw) has a separate
    minimiser. Condensed over its own inputs :math:`\tau` it is

    .. math:: \min_\tau \tfrac12 \tau^\top H \tau + g^\top \tau
        \quad \text{s.t.}\ C\tau \le d

    (its share of Eq. 3.9 and of the boxes 3.6; H is positive definite as R is). The
    unconstrained minimiser :math:`\tau^* = -H^{-1} g` (one Cholesky solve) is the
    answer whenever it satisfies :math:`C\tau^* \le d`; otherwise the substitution
    :math:`\tau = \tau^* + L^{-\top} w` (:math:`H = L L^\top`) makes it the least-distance
    problem :math:`\min \|w\|` s.t. :math:`C L^{-\top} w \le d - C\tau^*`, solved exactly
    by non-negative least squares (Lawson & Hanson 1974, *Solving Least Squares
    Problems*, ch. 23, algorithm LDP; :func:`scipy.optimize.nnls`).
    """

    def __init__(
        self,
        ctrl: LinearMPC,
        states: np.ndarray,
        inputs: np.ndarray,
        envelope: tuple[np.ndarray, np.ndarray],
    ) -> None:
        cfg = ctrl.config
        n_h = cfg.horizon_steps
        self.states, self.inputs = states, inputs
        ns, ni = states.size, inputs.size
        a_s = ctrl.A[np.ix_(states, states)]
        b_s = ctrl.B[np.ix_(states, inputs)]
        nv = n_h * ni
        e_mat = np.zeros((n_h + 1, ns, nv))
        f_mat = np.zeros((n_h + 1, ns, ns))
        f_mat[0] = np.eye(ns)
        for t in range(n_h):
            e_mat[t + 1] = a_s @ e_mat[t]
            e_mat[t + 1][:, t * ni : (t + 1) * ni] += b_s
            f_mat[t + 1] = a_s @ f_mat[t]
        q_s = ctrl.Q[np.ix_(states, states)]
        qn_s = ctrl.Q_N[np.ix_(states, states)]
        r_s = ctrl.R[np.ix_(inputs, inputs)]
        hess = np.kron(np.eye(n_h), r_s)
        g_x = np.zeros((nv, ns))
        g_r = np.zeros((nv, n_h * ns))
        for j in range(1, n_h + 1):
            eq_j = e_mat[j].T @ (q_s if j < n_h else qn_s)
            hess += eq_j @ e_mat[j]
            g_x += eq_j @ f_mat[j]
            g_r[:, (j - 1) * ns : j * ns] = eq_j
        self._chol = scipy.linalg.cho_factor(0.5 * (hess + hess.T), lower=True)
        # tau* = -H^-1 g, g = G_x x_0 - G_r vec(x^r) - vec(R u^r): the solves done once
        self._k_x = scipy.linalg.cho_solve(self._chol, g_x)
        self._k_r = scipy.linalg.cho_solve(self._chol, g_r)
        self._k_u = scipy.linalg.cho_solve(self._chol, np.kron(np.eye(n_h), r_s))
        # rows: inputs (all steps), bounded states (steps 1..N)
        bounded = np.flatnonzero(ctrl.x_hi[states] > ctrl.x_lo[states])
        eye = np.eye(nv)
        c_rows = [eye, -eye]
        d_const = [np.tile(ctrl.u_hi[inputs], n_h), -np.tile(ctrl.u_lo[inputs], n_h)]
        d_x = [np.zeros((nv, ns)), np.zeros((nv, ns))]
        hi, lo = ctrl.x_hi[states][bounded], -ctrl.x_lo[states][bounded]
        for j in range(1, n_h + 1):
            c_rows += [e_mat[j][bounded], -e_mat[j][bounded]]
            d_const += [hi, lo]
            d_x += [-f_mat[j][bounded], f_mat[j][bounded]]
        self._c = np.vstack(c_rows)
        self._d_const = np.concatenate(d_const)
        self._d_x = np.vstack(d_x)
        self._n_in_rows = 2 * nv
        self._bounded, self._hi, self._lo = bounded, hi, lo
        rate, lag = envelope
        steps = np.arange(1, n_h + 1)[:, None]
        self._decay = rate[bounded][None, :] * np.maximum(steps - lag[bounded][None, :], 0.0)
        # LDP data: G = C L^-T (m, nv)
        self._g_ldp = scipy.linalg.solve_triangular(self._chol[0], self._c.T, lower=True).T
        self._e_all = e_mat.reshape((n_h + 1) * ns, nv)
        self._f_all = f_mat.reshape((n_h + 1) * ns, ns)
        self._n_h, self._ns, self._ni = n_h, ns, ni
        self._tau = np.zeros(nv)
        self._d = self._d_const.copy()
        self._x0 = np.zeros(ns)
        sel = np.eye(ns)[bounded]
        self._box_sel = np.vstack([sel, -sel])  # x_0 outside [lo, hi]: the envelope
        self._box_first = np.concatenate([hi, lo])

    def stage(self, x0: np.ndarray, x_ref: np.ndarray, u_ref: np.ndarray | None) -> None:
        """tau* and d for this step (x_0, the references; the braking envelope as in the QP)."""
        x0_s = x0[self.states]
        self._x0 = x0_s
        tau = self._k_r @ x_ref[1:, self.states].ravel() - self._k_x @ x0_s
        if u_ref is not None:
            tau += self._k_u @ u_ref[:, self.inputs].ravel()
        self._tau = tau
        d = self._d_const + self._d_x @ x0_s
        if (self._box_sel @ x0_s - self._box_first).max(initial=-1.0) > 0.0:
            xb = x0_s[self._bounded]
            n_h, nb, r0 = self._n_h, self._bounded.size, self._n_in_rows
            wide_hi, wide_lo = widened_bounds(xb, self._hi, self._lo, self._decay)
            rows = d[r0:].reshape(n_h, 2, nb)
            rows[:, 0] += wide_hi - self._hi
            rows[:, 1] += wide_lo - self._lo
        self._d = d

    def solve(self, states: np.ndarray, inputs: np.ndarray) -> bool:
        """Write the chain's plan into ``states`` (N+1, nx) and ``inputs``; False if infeasible."""
        tau = self._tau
        slack = self._d - self._c @ tau
        if (slack + 1e-9 * (1.0 + np.abs(self._d))).min() < 0.0:
            # least distance: min |w| s.t. G w <= slack, as NNLS of [-G'; -slack'] u ~ e_n+1
            nv = tau.size
            e_mat = np.vstack([-self._g_ldp.T, -slack[None, :]])
            f_vec = np.zeros(nv + 1)
            f_vec[-1] = 1.0
            u, _ = scipy.optimize.nnls(e_mat, f_vec, maxiter=50 * e_mat.shape[1])
            resid = e_mat @ u - f_vec
            if abs(resid[-1]) < 1e-12:
                return False
            w = -resid[:nv] / resid[-1]
            tau = tau + scipy.linalg.solve_triangular(self._chol[0], w, lower=True, trans="T")
            if np.any(self._d - self._c @ tau < -1e-7 * (1.0 + np.abs(self._d))):
                return False
        ns = self._ns
        states[:, self.states] = (self._e_all @ tau + self._f_all @ self._x0).reshape(-1, ns)
        inputs[:, self.inputs] = tau.reshape(self._n_h, self._ni)
        return True

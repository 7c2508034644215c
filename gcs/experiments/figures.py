r"""The thesis' geometric figures: a set and its safety half-space (Fig. 3.3), and the
half-space every normal rule gives for the same pair (appendix A.2, Fig. A.2).

Both draw the rows the MPC is given (:func:`gcs.core.safety.halfspaces`): the controlled
drone's position :math:`p` must satisfy :math:`a^T p \ge b` with :math:`b = \rho(a \mid
\hat X) + r`, the support of the predicted position set in the normal's direction plus the
safety radius (thesis §3.3.1, "the position of UAVc is restricted to the shadow area").
matplotlib runs with the Agg backend; each writer returns the PNG it wrote.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from gcs import thesis
from gcs.core.safety import Method, halfspaces
from gcs.core.sets import Ellipsoid
from gcs.experiments.loop import LoopResult
from gcs.experiments.report import _pyplot, ellipse_outline_ne

RULES: tuple[Method, ...] = ("tangent", "closest", "above", "behind")
"""The normal rules of :func:`gcs.core.safety.halfspaces`, in the order Fig. A.2 draws them."""


def _shade_halfplane(
    ax: Any,
    normal_xy: np.ndarray,
    offset: float,
    xlim: tuple[float, float],
    ylim: tuple[float, float],
) -> None:
    """Shade ``{(x, y) : normal . (x, y) >= offset}`` within the axes' limits and draw its
    boundary line."""
    xs = np.linspace(*xlim, 200)
    ys = np.linspace(*ylim, 200)
    gx, gy = np.meshgrid(xs, ys)
    side = normal_xy[0] * gx + normal_xy[1] * gy - offset
    ax.contourf(gx, gy, side, levels=[0.0, np.inf], colors=["tab:green"], alpha=0.18)
    ax.contour(gx, gy, side, levels=[0.0], colors=["tab:green"], linewidths=1.5)


def _most_binding(result: LoopResult) -> tuple[dict[str, Any], int]:
    """The snapshot and plan step ``j`` (0-based row) whose planned position lies closest to
    its half-space among those the run kept (the most binding row)."""
    best, best_j, best_margin = None, 0, np.inf
    for snap in result.snapshots:
        rows = snap["halfspace_rows"]
        if rows is None:
            continue
        normals, offsets = rows
        margins = np.einsum("jd,jd->j", normals, snap["plan"][1:]) - offsets
        j = int(np.argmin(margins))
        if margins[j] < best_margin:
            best, best_j, best_margin = snap, j, float(margins[j])
    if best is None:
        raise ValueError("the run kept no snapshot with a half-space")
    return best, best_j


def write_halfspace_figure(result: LoopResult, out_dir: Path) -> Path:
    """Fig. 3.3: one predicted intruder set, its half-space and the feasible side shaded.

    The row drawn is the one of ``result``'s snapshots whose planned position lies closest
    to its half-space: the predicted set of that plan step (north-east projection), the
    set grown by the safety radius (its outer ellipsoid, dashed), the line
    :math:`a^T p = b` at the planned altitude, the shaded side the positions the MPC may
    plan there, and the whole plan on top.
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    snap, j = _most_binding(result)
    sid = next(iter(snap["horizon_sets"]))
    center, shape = snap["horizon_sets"][sid][j]
    normals, offsets = snap["halfspace_rows"]
    normal, offset = normals[j], float(offsets[j])
    plan = snap["plan"]
    p_j = plan[j + 1]
    # a^T p >= b at the planned altitude: a_n n + a_e e >= b - a_d d
    offset_ne = offset - float(normal[2] * p_j[2])
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7, 6))
    the_set = Ellipsoid(center=center, shape=shape)
    radius = float(result.metrics["safety_radius_m"])
    grown = the_set.minkowski_sum(Ellipsoid(center=np.zeros(3), shape=radius**2 * np.eye(3)))
    outline = ellipse_outline_ne(the_set)
    grown_outline = ellipse_outline_ne(grown)
    span = max(4.0, 1.2 * float(np.ptp(grown_outline, axis=0).max()))
    mid = 0.5 * (center[:2] + p_j[:2])
    elim = (mid[1] - span, mid[1] + span)
    nlim = (mid[0] - span, mid[0] + span)
    # x = east, y = north: the normal's (east, north) components
    _shade_halfplane(ax, np.array([normal[1], normal[0]]), offset_ne, elim, nlim)
    ax.plot(outline[:, 1], outline[:, 0], color="tab:red", lw=2, label="predicted intruder set")
    ax.plot(
        grown_outline[:, 1],
        grown_outline[:, 0],
        "--",
        color="tab:red",
        lw=1,
        label=f"grown by the safety radius {radius:g} m",
    )
    ax.plot(plan[1:, 1], plan[1:, 0], "b.-", ms=5, label="planned positions")
    ax.plot(p_j[1], p_j[0], "bs", ms=8, label=f"plan step {j + 1} (this set's)")
    ax.plot([], [], color="tab:green", lw=6, alpha=0.3, label="feasible side a'p >= b")
    ax.set_xlim(*elim)
    ax.set_ylim(*nlim)
    ax.set_aspect("equal")
    ax.set_xlabel("east, m")
    ax.set_ylabel("north, m")
    m = result.metrics
    ax.set_title(
        f"Reachable set with its half-space (cf. thesis Fig. 3.3): step {snap['step']}, "
        f"tau_u = {m['uplink_steps']}, tau_d = {m['downlink_steps']}",
        fontsize=9,
    )
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    path = out_dir / "fig3_3_halfspace.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def hyperplane_examples() -> list[dict[str, Any]]:
    """The pair of appendix A.2's example and the half-space each rule gives for it.

    An intruder set elongated and tilted in the north-down plane, the controlled drone's
    linearisation point beside and above it, the intruder travelling north; every rule's
    normal then lies in that plane (nothing east). Each entry: ``rule``, ``normal_ned``,
    ``offset_m``, and the pair (``center_ned_m``, ``shape_m2``, ``p_bar_ned_m``,
    ``radius_m``).
    """
    alt = -thesis.ALTITUDE_M
    center = np.array([0.0, 0.0, alt])
    tilt = np.deg2rad(30.0)
    rot = np.array(
        [[np.cos(tilt), 0.0, -np.sin(tilt)], [0.0, 1.0, 0.0], [np.sin(tilt), 0.0, np.cos(tilt)]]
    )
    shape = rot @ np.diag([9.0, 1.0, 1.0]) @ rot.T
    p_bar = np.array([1.5, 0.0, alt - 3.5])
    radius = thesis.SAFETY_RADIUS_M

    def support(normals: np.ndarray) -> np.ndarray:
        quad = np.einsum("ni,ij,nj->n", normals, shape, normals)
        return normals @ center + np.sqrt(quad)

    out = []
    for rule in RULES:
        hs = halfspaces(
            p_bar[None],
            center[None],
            shape[None],
            support,
            radius,
            rule,
            travel_ned=np.array([1.0, 0.0, 0.0]),
        )
        out.append(
            {
                "rule": rule,
                "normal_ned": hs.normals[0].copy(),
                "offset_m": float(hs.offsets[0]),
                "center_ned_m": center,
                "shape_m2": shape,
                "p_bar_ned_m": p_bar,
                "radius_m": radius,
            }
        )
    return out


def write_hyperplane_rules(out_dir: Path) -> Path:
    """Fig. A.2: the half-space of each normal rule for the same set and drone position,
    drawn in the north-up plane (shaded: the side the drone may be on)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    examples = hyperplane_examples()
    plt = _pyplot()
    fig, axes = plt.subplots(1, len(examples), figsize=(4.2 * len(examples), 4.4))
    first = examples[0]
    c, q, p_bar = first["center_ned_m"], first["shape_m2"], first["p_bar_ned_m"]
    # north-up coordinates: x = north, y = -down
    nd = Ellipsoid(center=c, shape=q).project([0, 2])
    vals, vecs = np.linalg.eigh(nd.shape)
    angle = np.linspace(0.0, 2.0 * np.pi, 120)
    ring = nd.center[:, None] + (vecs * np.sqrt(np.clip(vals, 0.0, None))) @ np.vstack(
        [np.cos(angle), np.sin(angle)]
    )
    xlim = (c[0] - 6.0, c[0] + 6.0)
    ylim = (-c[2] - 6.0, -c[2] + 6.0)
    for ax, ex in zip(axes, examples, strict=True):
        a = ex["normal_ned"]
        _shade_halfplane(ax, np.array([a[0], -a[2]]), ex["offset_m"], xlim, ylim)
        ax.plot(ring[0], -ring[1], color="tab:red", lw=2, label="intruder set")
        ax.plot(p_bar[0], -p_bar[2], "bs", ms=7, label="drone (linearisation point)")
        ax.annotate(
            "",
            xy=(c[0] + 2.0, -c[2]),
            xytext=(c[0], -c[2]),
            arrowprops={"arrowstyle": "->", "color": "tab:red"},
        )
        ax.set_xlim(*xlim)
        ax.set_ylim(*ylim)
        ax.set_aspect("equal")
        ax.set_xlabel("north, m")
        ax.set_ylabel("up, m")
        ax.set_title(f"rule: {ex['rule']}", fontsize=10)
        ax.legend(loc="lower left", fontsize=7)
    fig.suptitle(
        "The half-space each normal rule gives for the same pair (cf. thesis Fig. A.2); "
        "arrow: the intruder's travel",
        fontsize=10,
    )
    fig.tight_layout()
    path = out_dir / "figA_2_hyperplane_rules.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path

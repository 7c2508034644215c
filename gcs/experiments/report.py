"""Figures and files for the offline scenarios (the I/O half of :mod:`gcs.experiments.scenarios`).

matplotlib runs with the non-interactive Agg backend; every writer returns the
paths it wrote.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any

import numpy as np

from gcs.core.sets import Ellipsoid
from gcs.experiments.loop import LoopResult
from gcs.experiments.scenarios import OutputPredictionResult, PredictionResult


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def ellipse_outline_ne(ellipsoid: Ellipsoid, points: int = 90) -> np.ndarray:
    """Boundary of the north-east projection of a position ellipsoid, as (points, 2) (n, e).

    The boundary of E(c, Q) in 2-D is ``c + L u`` for unit vectors ``u``, with
    ``L L^T = Q`` (a symmetric square root via ``eigh``; degenerate shapes give
    a segment or a point).
    """
    ne = ellipsoid.project([0, 1]) if ellipsoid.dim > 2 else ellipsoid
    vals, vecs = np.linalg.eigh(ne.shape)
    root = vecs * np.sqrt(np.clip(vals, 0.0, None))
    angle = np.linspace(0.0, 2.0 * np.pi, points)
    unit = np.stack([np.cos(angle), np.sin(angle)])
    return (ne.center[:, None] + root @ unit).T


def _set_panel(ax: Any, sets: list[Ellipsoid], truth: np.ndarray, title: str) -> None:
    """One step's position set after another (north-east outlines, coloured by step) and the
    true path, on ``ax``."""
    cmap = _pyplot().get_cmap("viridis")
    for i, ell in enumerate(sets):
        outline = ellipse_outline_ne(ell)
        ax.plot(outline[:, 1], outline[:, 0], color=cmap(i / max(len(sets) - 1, 1)), lw=1)
    ax.plot(truth[:, 1], truth[:, 0], "k.-", lw=1, ms=3, label="true position")
    ax.set_title(title, fontsize=10)
    ax.set_xlabel("east, m")
    ax.set_ylabel("north, m")
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend(loc="best", fontsize=8)


def _size_panel(ax: Any, steps: list[Any], series: list[tuple[list[Any], str, str]]) -> None:
    """Set areas per step, one ``(values, style, label)`` line each, log scale, on ``ax``."""
    for values, style, label in series:
        ax.plot(steps, values, style, label=label)
    ax.set_yscale("log")
    ax.set_xlabel("step")
    ax.set_ylabel("area of the north-east projection, m^2")
    ax.set_title("Set size per step", fontsize=10)
    ax.legend(fontsize=8)


def write_prediction(result: PredictionResult, out_dir: Path) -> dict[str, Path]:
    """Write the Fig. 2.2 / 2.3 reproduction: PNG, CSV and JSON of areas and volumes.

    Returns
    -------
    dict
        ``{"png": ..., "csv": ..., "json": ...}``.
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    rows = result.table()
    csv_path = out_dir / "prediction_sizes.csv"
    with csv_path.open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0].keys()))
        writer.writeheader()
        writer.writerows(rows)
    json_path = out_dir / "prediction_sizes.json"
    cfg = result.config
    json_path.write_text(
        json.dumps(
            {
                "delay_steps": cfg.delay_steps,
                "steps": cfg.steps,
                "dt_s": cfg.dt_s,
                "max_acc_h_m_s2": cfg.max_acc_h_m_s2,
                "max_acc_v_m_s2": cfg.max_acc_v_m_s2,
                "rows": rows,
            },
            indent=2,
        )
    )
    plt = _pyplot()
    fig, axes = plt.subplots(1, 3, figsize=(16, 5.2))
    truth = np.array([r.true_pos_ned_m for r in result.records])
    titles = (
        "Initial condition only (Eq. 2.2, cf. Fig. 2.2)",
        f"Delayed state measurements, tau = {cfg.delay_steps} (Alg. 1, cf. Fig. 2.3)",
    )
    for ax, attr, title in zip(
        axes[:2], ("initial_condition", "delayed_state"), titles, strict=True
    ):
        _set_panel(ax, [getattr(r, attr) for r in result.records], truth, title)
    _size_panel(
        axes[2],
        [r["step"] for r in rows],
        [
            ([r["ic_area_m2"] for r in rows], "o-", "initial condition"),
            ([r["ds_area_m2"] for r in rows], "s-", f"delayed state, tau={cfg.delay_steps}"),
        ],
    )
    fig.tight_layout()
    png_path = out_dir / "prediction.png"
    fig.savefig(png_path, dpi=110)
    plt.close(fig)
    return {"png": png_path, "csv": csv_path, "json": json_path}


def write_output_prediction(result: OutputPredictionResult, out_dir: Path) -> dict[str, Path]:
    """Write the output-measurement counterpart of Fig. 2.3 (Algorithm 2): PNG and JSON.

    Left: the sets the GCS plans with, :math:`S_{k|k-tau}` (measurement update every
    step); middle: the same filter without updates after :math:`z_0`, :math:`S_{k|0}`;
    right: their north-east areas per step and the filter's own estimate's.

    Returns
    -------
    dict
        ``{"png": ..., "json": ...}``.
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    cfg = result.config
    pc = cfg.prediction
    rows = result.table()
    json_path = out_dir / "output_prediction.json"
    json_path.write_text(
        json.dumps(
            {
                "delay_steps": pc.delay_steps,
                "steps": pc.steps,
                "position_noise_m": cfg.position_noise_m,
                "dt_s": pc.dt_s,
                "rows": rows,
            },
            indent=2,
        )
    )
    plt = _pyplot()
    fig, axes = plt.subplots(1, 3, figsize=(16, 5.2))
    truth = np.array([r.true_pos_ned_m for r in result.records])
    meas = np.array([r.measured_pos_ned_m for r in result.records])
    titles = (
        f"With the measurement update, tau = {pc.delay_steps} (Alg. 2, cf. Fig. 2.3)",
        "Without it: X0 predicted (cf. Fig. 2.2)",
    )
    for ax, attr, title in zip(axes[:2], ("with_update", "without_update"), titles, strict=True):
        label = f"measured (noise <= {cfg.position_noise_m:g} m)"
        ax.plot(meas[:, 1], meas[:, 0], "r+", ms=5, label=label)
        _set_panel(ax, [getattr(r, attr) for r in result.records], truth, title)
    _size_panel(
        axes[2],
        [r["step"] for r in rows],
        [
            ([r["without_update_area_m2"] for r in rows], "o-", "without update"),
            ([r["with_update_area_m2"] for r in rows], "s-", f"with update, tau={pc.delay_steps}"),
            ([r["estimate_area_m2"] for r in rows], "^-", "filter estimate S_m|m"),
        ],
    )
    fig.tight_layout()
    png_path = out_dir / "output_prediction.png"
    fig.savefig(png_path, dpi=110)
    plt.close(fig)
    return {"png": png_path, "json": json_path}


def _colours(paths: dict[int, np.ndarray]) -> dict[int, str]:
    """One colour per intruder, in sysid order of appearance."""
    return {sid: _INTRUDER_COLOURS[i % len(_INTRUDER_COLOURS)] for i, sid in enumerate(paths)}


def write_loop(result: LoopResult, out_dir: Path) -> Path:
    """Fig. 3.4-style plot of one closed loop into ``out_dir``: paths, predicted sets,
    half-spaces, plans; returns the PNG written."""
    out_dir.mkdir(parents=True, exist_ok=True)
    plt = _pyplot()
    m = result.metrics
    fig, ax = plt.subplots(figsize=(7, 7))
    own = result.own_pos_ned_m
    paths = result.intruders_pos_ned_m or {0: result.intruder_pos_ned_m}
    multi = len(paths) > 1
    colours = _colours(paths)
    for snap in result.snapshots:
        if multi:
            # first and last plan instant of every intruder, and every intruder's half-space
            drawn = [
                (sid, s) for sid, sets in snap["horizon_sets"].items() for s in (sets[0], sets[-1])
            ]
            cuts = list(zip(snap["horizon_sets"], snap["halfspaces"], strict=True))
        else:
            drawn = [(next(iter(colours)), s) for s in snap["sets"]]
            cuts = [] if snap["halfspace"] is None else [(next(iter(colours)), snap["halfspace"])]
        for sid, (center, shape) in drawn:
            outline = ellipse_outline_ne(Ellipsoid(center=center, shape=shape))
            ax.plot(outline[:, 1], outline[:, 0], color=colours[sid], lw=0.6, alpha=0.6)
        for sid, (normal, offset) in cuts:
            center = np.asarray(snap["horizon_sets"][sid][0][0] if multi else snap["sets"][0][0])
            _draw_halfspace(ax, np.asarray(normal), float(offset), center)
        ax.plot(snap["plan"][:, 1], snap["plan"][:, 0], color="tab:blue", lw=0.6, alpha=0.5)
    ax.plot(own[:, 1], own[:, 0], "b-", lw=1.5, label="controlled (true)")
    for sid, intr in paths.items():
        label = f"intruder {sid} (true)" if multi else "intruder (true)"
        ax.plot(intr[:, 1], intr[:, 0], "--", color=colours[sid], lw=1.2, label=label)
        ax.plot([intr[0, 1]], [intr[0, 0]], "o", color=colours[sid])
    ax.plot([own[0, 1]], [own[0, 0]], "bo")
    if m["kind"] == "avoidance":
        ax.plot([result.goal_ned_m[1]], [result.goal_ned_m[0]], "k*", ms=12, label="goal")
    ax.set_xlabel("east, m")
    ax.set_ylabel("north, m")
    ax.set_aspect("equal", adjustable="datalim")
    who = f"{len(paths)} intruders, " if multi else ""
    if m.get("model", "quadrotor12") != "quadrotor12":
        who += f"{m['model']} MPC, "
    ax.set_title(
        f"{m['kind']}: {who}tau_u = {m['uplink_steps']}, tau_d = {m['downlink_steps']} steps; "
        f"min separation {m['min_separation_m']:.2f} m",
        fontsize=10,
    )
    ax.legend(fontsize=8, loc="best")
    fig.tight_layout()
    suffix = f"_k{len(paths)}" if multi else ""
    # a run of another model or estimator than the thesis' gets its own file
    for key, usual, short in (
        ("model", "quadrotor12", {"double_integrator3": "di"}),
        ("estimator", "delayed_state", {"delayed_output": "output"}),
        ("terminal", "none", {"stop": "stop"}),
    ):
        if m.get(key, usual) != usual:
            suffix += "_" + short.get(m[key], m[key])
    path = out_dir / f"{m['kind']}{suffix}_u{m['uplink_steps']}_d{m['downlink_steps']}.png"
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


_INTRUDER_COLOURS = (
    "tab:red",
    "tab:orange",
    "tab:purple",
    "tab:brown",
    "tab:pink",
    "tab:olive",
    "tab:cyan",
    "tab:gray",
    "darkred",
    "darkgreen",
)


def _draw_halfspace(ax: Any, normal: np.ndarray, offset: float, center: np.ndarray) -> None:
    """The line ``a . x = offset`` at the set's altitude, around its point closest to ``center``."""
    n_ne = normal[:2]
    if float(np.linalg.norm(n_ne)) <= 1e-6:
        return
    gap = offset - float(normal @ center)
    base = center[:2] + n_ne * gap / float(n_ne @ n_ne)
    tangent = np.array([-n_ne[1], n_ne[0]]) / float(np.linalg.norm(n_ne))
    seg = base[None, :] + np.outer(np.linspace(-3, 3, 2), tangent)
    ax.plot(seg[:, 1], seg[:, 0], color="tab:green", lw=0.8, alpha=0.7)


def write_multi_prediction(result: LoopResult, out_dir: Path, *, instants: int = 4) -> Path:
    """The reachable-set figure (cf. thesis Fig. 2.3) for several intruders.

    Left: at ``instants`` snapshot steps spread over the run, every intruder's
    predicted position sets over the whole horizon (delayed-state prediction,
    Alg. 1 / Eq. 2.6) with its true path. Right: the area of the north-east
    projection of each set against its plan index (the sets grow with the time
    from the measurement, ``tau_d + tau_u + j`` steps).

    ``result`` is a run with ``intruders_pos_ned_m`` and snapshots with
    ``horizon_sets``; the PNG goes into ``out_dir`` and its path is returned.
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    plt = _pyplot()
    m = result.metrics
    paths = result.intruders_pos_ned_m
    colours = _colours(paths)
    snaps = list(result.snapshots)
    picks = sorted({snaps[round(i)]["step"] for i in np.linspace(0, len(snaps) - 1, instants)})
    fig, (ax, ax_size) = plt.subplots(1, 2, figsize=(14, 6.5))
    for snap in (s for s in snaps if s["step"] in picks):
        for sid, sets in snap["horizon_sets"].items():
            for j, (center, shape) in enumerate(sets):
                outline = ellipse_outline_ne(Ellipsoid(center=center, shape=shape))
                ax.plot(
                    outline[:, 1],
                    outline[:, 0],
                    color=colours[sid],
                    lw=0.7,
                    alpha=0.35 + 0.65 * (j + 1) / len(sets),
                )
        ax.plot(snap["plan"][:, 1], snap["plan"][:, 0], color="tab:blue", lw=0.8, alpha=0.7)
    for sid, intr in paths.items():
        ax.plot(
            intr[:, 1], intr[:, 0], "--", color=colours[sid], lw=1.0, label=f"intruder {sid} (true)"
        )
    own = result.own_pos_ned_m
    ax.plot(own[:, 1], own[:, 0], "b-", lw=1.2, label="controlled (true)")
    ax.plot([result.goal_ned_m[1]], [result.goal_ned_m[0]], "k*", ms=12, label="goal")
    ax.set_xlabel("east, m")
    ax.set_ylabel("north, m")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_title(
        f"Predicted sets of {len(paths)} intruders over the horizon at steps "
        f"{', '.join(str(p) for p in picks)}",
        fontsize=10,
    )
    ax.legend(fontsize=8, loc="best")
    last = snaps[-1]
    for sid, sets in last["horizon_sets"].items():
        areas = [Ellipsoid(center=c, shape=q).project([0, 1]).volume() for c, q in sets]
        ax_size.plot(
            np.arange(1, len(areas) + 1), areas, "o-", color=colours[sid], label=f"intruder {sid}"
        )
    ax_size.set_xlabel("plan index j (set predicted tau_d + tau_u + j steps ahead)")
    ax_size.set_ylabel("area of the north-east projection, m^2")
    ax_size.set_title(
        f"Set size along the horizon at step {last['step']} "
        f"(tau_u = {m['uplink_steps']}, tau_d = {m['downlink_steps']})",
        fontsize=10,
    )
    ax_size.legend(fontsize=8)
    fig.tight_layout()
    path = out_dir / f"multi_sets_k{len(paths)}_u{m['uplink_steps']}_d{m['downlink_steps']}.png"
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path

"""The ``scenario thesis`` report: every thesis experiment's table and figure, each figure
with a caption naming the thesis figure it reproduces (thesis chapters 2 and 3, appendix A).

The figures: Figs. 2.2/2.3 (:func:`gcs.experiments.report.write_prediction`), their
output-measurement counterpart (Algorithm 2, :func:`gcs.experiments.report.
write_output_prediction`), Fig. 3.3 and Fig. A.2 (:mod:`gcs.experiments.figures`), Fig. 3.4
(avoidance at delays 1-4) and Figs. 3.6-3.9 (tracking, :func:`gcs.experiments.report.
write_loop`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from gcs.experiments.figures import write_halfspace_figure, write_hyperplane_rules
from gcs.experiments.loop import LoopResult
from gcs.experiments.report import write_loop, write_output_prediction, write_prediction
from gcs.experiments.scenarios import (
    OutputPredictionConfig,
    PredictionConfig,
    run_output_prediction,
    run_prediction,
)

OUTPUT_FIGURE_NOISE_M = 0.2
"""Position noise of the report's Algorithm 2 figure, m: large enough to see."""

TRACKING_FIGURES = {(1, 1, "quadrotor12"): "3.6", (2, 2, "quadrotor12"): "3.7"}
TRACKING_FIGURES |= {(3, 1, "quadrotor12"): "3.8", (1, 1, "double_integrator3"): "3.9"}
"""The thesis figure of each tracking run: (tau_u, tau_d, MPC model) -> figure. The thesis
shows (1, 1) twice, Fig. 3.9 with another control system (Fig. 3.5: "different control
systems and different communication delays"); ours is the double-integrator MPC the live
runner flies."""


def _md_table(header: tuple[str, ...], rows: list[tuple[str, ...]]) -> list[str]:
    """A Markdown table's lines."""
    return [
        "| " + " | ".join(header) + " |",
        "|" + "---|" * len(header),
        *("| " + " | ".join(row) + " |" for row in rows),
    ]


_FORMATS = {
    "min_separation_m": "{:.2f}",
    "path_length_m": "{:.2f}",
    "time_to_goal_s": "{:.1f}",
    "containment_rate": "{:.3f}",
    "mean_speed_m_s": "{:.3f}",
    "mean_gap_m": "{:.2f}",
    "solve_ms_median": "{:.2f}",
    "solve_ms_p99": "{:.2f}",
}
"""How the thesis report prints a metric (default ``str``; None prints ``-``)."""
_AVOID_KEYS: tuple[str, ...] = (
    "uplink_steps",
    "goal_reached",
    "collision",
    "min_separation_m",
    "path_length_m",
)
_AVOID_KEYS += ("time_to_goal_s", "infeasible_steps", "containment_rate")
_TRACK_KEYS: tuple[str, ...] = ("uplink_steps", "downlink_steps", "model", "collision")
_TRACK_KEYS += ("min_separation_m",)
_TRACK_KEYS += ("mean_speed_m_s", "mean_gap_m", "stops", "containment_rate")
_SOLVE_KEYS: tuple[str, ...] = (
    "kind",
    "uplink_steps",
    "downlink_steps",
    "solve_ms_median",
    "solve_ms_p99",
)
_SOLVE_KEYS += ("over_time_limit_steps",)


def _cells(metrics: dict[str, Any], keys: tuple[str, ...]) -> tuple[str, ...]:
    """One row of the thesis report: ``metrics[key]`` printed as :data:`_FORMATS` says."""
    return tuple(
        "-" if metrics[k] is None else _FORMATS.get(k, "{}").format(metrics[k]) for k in keys
    )


def _tracking_caption(result: LoopResult) -> str:
    m = result.metrics
    figure = TRACKING_FIGURES.get((m["uplink_steps"], m["downlink_steps"], m["model"]))
    cf = f"cf. thesis Fig. {figure}" if figure else "no thesis figure"
    return (
        f"Tracking, tau_u = {m['uplink_steps']}, tau_d = {m['downlink_steps']}, {m['model']} ({cf})"
    )


def _figure(path: Path, caption: str) -> list[str]:
    """A figure and its caption, as Markdown lines."""
    return [f"![{caption}]({path.name})", "", f"*{caption}.*", ""]


def figure_lines(avoid: list[LoopResult], out_dir: Path) -> list[str]:
    """Write the set figures (Figs. 2.2/2.3, the Algorithm 2 one, 3.3, A.2) into ``out_dir``;
    their Markdown section."""
    seed = avoid[0].config.seed if avoid else 0
    pred = write_prediction(run_prediction(PredictionConfig(seed=seed)), out_dir)["png"]
    noise = OUTPUT_FIGURE_NOISE_M
    output = write_output_prediction(
        run_output_prediction(
            OutputPredictionConfig(
                prediction=PredictionConfig(steps=30, seed=seed), position_noise_m=noise
            )
        ),
        out_dir,
    )["png"]
    widest = max(avoid, key=lambda r: r.metrics["uplink_steps"] + r.metrics["downlink_steps"])
    return [
        "## Reachable sets and half-spaces",
        "",
        *_figure(
            pred,
            "Predicted position sets from the initial condition only and from delayed state "
            "measurements, tau = 4 (cf. thesis Figs. 2.2 and 2.3)",
        ),
        *_figure(
            output,
            f"Algorithm 2: positions measured through noise within {noise:g} m, sets with and "
            "without the measurement update and their sizes (the output-measurement "
            "counterpart of thesis Fig. 2.3; the thesis has no such figure)",
        ),
        *_figure(
            write_halfspace_figure(widest, out_dir),
            "A predicted set, its half-space and the feasible side shaded (cf. thesis Fig. "
            "3.3). The offset comes from the exact support of the predicted set (a sum of "
            "ellipsoids), so the line may cut the displayed outer ellipsoid",
        ),
        *_figure(
            write_hyperplane_rules(out_dir),
            "The half-space of each normal rule for the same set and position (cf. thesis "
            "appendix A.2, Fig. A.2)",
        ),
    ]


def write_thesis(avoid: list[LoopResult], track: list[LoopResult], out_dir: Path) -> Path:
    """The ``scenario thesis`` report: Markdown with the tables, the figures and their
    captions (module docstring)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    avoid_rows = [_cells(r.metrics, _AVOID_KEYS) for r in avoid]
    track_rows = [_cells(r.metrics, _TRACK_KEYS) for r in track]
    solve_rows = [_cells(r.metrics, _SOLVE_KEYS) for r in [*avoid, *track]]
    lines = [
        "# Thesis experiments reproduced offline",
        "",
        "Algorithm 5 closed loops (`delaygcs scenario thesis`): the controlled drone on its",
        "linear model, the intruder on a continuous bounded-acceleration flight, delays as",
        "step queues. Geometry and bounds: `gcs/thesis.py` (Table 3.1 scaled by "
        f"{thesis_scale()}). Intruder sets: {_estimator_words(avoid + track)}.",
        "",
        "## Collision avoidance (thesis Fig. 3.4: more delay, larger sets, longer path)",
        "",
        *_md_table(
            (
                "delay (steps each way)",
                "goal reached",
                "collision",
                "min separation, m",
                "path length, m",
                "time to goal, s",
                "infeasible steps",
                "containment",
            ),
            avoid_rows,
        ),
        "",
        *[
            line
            for r in avoid
            for line in _figure(
                write_loop(r, out_dir),
                f"Avoidance, delay {r.metrics['uplink_steps']} steps each way (cf. thesis "
                "Fig. 3.4)",
            )
        ],
        "## Tracking (thesis Figs. 3.6-3.9: more delay, larger sets, slower tracking)",
        "",
        *_md_table(
            (
                "tau_u",
                "tau_d",
                "MPC model",
                "collision",
                "min separation, m",
                "mean speed, m/s",
                "mean gap, m",
                "stops",
                "containment",
            ),
            track_rows,
        ),
        "",
        *[line for r in track for line in _figure(write_loop(r, out_dir), _tracking_caption(r))],
        "## Solver time on this machine",
        "",
        "Wall clock: the only figures of this report that change from run to run. Offline no",
        "solve is cut by the clock; a live runner would cut the steps counted in the last column.",
        "",
        *_md_table(
            (
                "run",
                "tau_u",
                "tau_d",
                "solve median, ms",
                "solve p99, ms",
                "steps over the live limit",
            ),
            solve_rows,
        ),
        "",
        *figure_lines(avoid, out_dir),
    ]
    path = out_dir / "thesis_report.md"
    path.write_text("\n".join(lines) + "\n")
    return path


def _estimator_words(runs: list[LoopResult]) -> str:
    """How the runs predicted the intruder (one line for the report's head)."""
    lines = sorted({r.config.mission.estimator_line for r in runs})
    return "; ".join(lines) if lines else "-"


def thesis_scale() -> float:
    """The uniform scale of Table 3.1 in force (:data:`gcs.thesis.SCALE`)."""
    from gcs import thesis

    return thesis.SCALE

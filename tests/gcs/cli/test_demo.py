"""``delaygcs demo --offline-only`` (the README's ``make demo`` without its live half): the
reachable-set figure, the thesis experiments with the estimator they ran and the report with
every figure; the live half is the API's end-to-end tests' path."""

from __future__ import annotations

from pathlib import Path

from tests.helpers.runs import delaygcs_output


def test_the_offline_demo_says_what_it_ran_and_writes_the_report(tmp_path: Path) -> None:
    out = delaygcs_output("demo", "--offline-only", "--out", str(tmp_path), timeout_s=300)
    assert "estimator delayed_state (Algorithm 1" in out
    report = tmp_path / "thesis" / "thesis_report.md"
    assert f"report written to {report}" in out
    pngs = sorted(p.name for p in (tmp_path / "thesis").glob("*.png"))
    assert {"fig3_3_halfspace.png", "figA_2_hyperplane_rules.png", "output_prediction.png"} <= set(
        pngs
    )
    for name in pngs:
        assert f"thesis/{name}" in out  # each figure is named on the console
    assert (tmp_path / "prediction" / "prediction.png").stat().st_size > 10_000

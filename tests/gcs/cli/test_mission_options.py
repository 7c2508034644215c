"""``--estimator``, ``--position-noise-m`` (issue 18 point 1), ``--terminal`` (point 4) and
``--intruder-model`` (point 5): the same options on ``run``, ``scenario`` and ``campaign``;
a noise bound without the estimator that has one is a clear error with exit status 2,
before anything is flown or bound."""

from __future__ import annotations

import pytest

from gcs.cli.common import estimator_fields, mission_fields
from gcs.cli.main import build_parser, main

TERMINAL_COMMANDS = (
    ["run", "avoidance"],
    ["scenario", "avoidance"],
    ["scenario", "tracking"],
    ["scenario", "multi"],
    ["scenario", "thesis"],
    ["campaign"],
)

COMMANDS = (
    ["run", "avoidance"],
    ["scenario", "avoidance"],
    ["scenario", "tracking"],
    ["scenario", "multi"],
    ["scenario", "thesis"],
    ["scenario", "prediction"],
    ["campaign"],
)


@pytest.mark.parametrize("command", COMMANDS, ids=" ".join)
def test_every_command_takes_the_estimator_and_its_noise_bound(command: list[str]) -> None:
    parser = build_parser()
    args = parser.parse_args(
        [*command, "--estimator", "delayed_output", "--position-noise-m", "0.2"]
    )
    assert estimator_fields(args) == {"estimator": "delayed_output", "position_noise_m": 0.2}
    default = parser.parse_args(command)  # the defaults stay as they were
    assert estimator_fields(default) == {"estimator": "delayed_state"}


@pytest.mark.parametrize("command", COMMANDS, ids=" ".join)
def test_a_noise_bound_without_delayed_output_is_refused(
    command: list[str], capsys: pytest.CaptureFixture[str]
) -> None:
    assert main([*command, "--position-noise-m", "0.2"]) == 2
    out = capsys.readouterr()
    assert "--position-noise-m" in out.out + out.err
    assert "delayed_output" in out.out + out.err


@pytest.mark.parametrize("value", ["0", "-0.1", "nan", "inf", "big"])
def test_the_noise_bound_is_a_positive_number(
    value: str, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as exc:
        build_parser().parse_args(
            ["scenario", "avoidance", "--estimator", "delayed_output", "--position-noise-m", value]
        )
    assert exc.value.code == 2
    assert "--position-noise-m" in capsys.readouterr().err


def test_an_unknown_estimator_is_refused(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        build_parser().parse_args(["run", "tracking", "--estimator", "kalman"])
    assert "invalid choice" in capsys.readouterr().err


@pytest.mark.parametrize("command", TERMINAL_COMMANDS, ids=" ".join)
def test_every_mission_command_takes_the_terminal_set_and_the_intruder_model(
    command: list[str],
) -> None:
    parser = build_parser()
    assert parser.parse_args([*command, "--terminal", "stop"]).terminal == "stop"
    assert parser.parse_args(command).terminal == "none"  # the default stays
    chosen = parser.parse_args([*command, "--intruder-model", "quadrotor12"])
    assert chosen.intruder_model == "quadrotor12"
    assert parser.parse_args(command).intruder_model == "double_integrator"


@pytest.mark.parametrize("command", TERMINAL_COMMANDS, ids=" ".join)
def test_every_mission_command_takes_the_solver_and_clarabel_stays_the_default(
    command: list[str], capsys: pytest.CaptureFixture[str]
) -> None:
    """Issue 19: ``--solver clarabel|daqp`` wherever a mission is flown; Clarabel unless
    a user chooses; anything else is refused by name."""
    parser = build_parser()
    assert mission_fields(parser.parse_args([*command, "--solver", "daqp"]))["solver"] == "daqp"
    assert mission_fields(parser.parse_args(command))["solver"] == "clarabel"
    with pytest.raises(SystemExit) as exc:
        parser.parse_args([*command, "--solver", "osqp"])
    assert exc.value.code == 2
    assert "--solver" in capsys.readouterr().err


def test_scenario_flies_the_terminal_set_it_is_given(capsys: pytest.CaptureFixture[str]) -> None:
    """``scenario avoidance --terminal stop``: the plan's end at rest costs time, never the
    guarantees (goal, no collision, separation, containment)."""
    import json

    assert (
        main(
            [
                "scenario",
                "avoidance",
                "--terminal",
                "stop",
                "--uplink-steps",
                "2",
                "--downlink-steps",
                "2",
                "--json",
            ]
        )
        == 0
    )
    m = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert m["terminal"] == "stop"
    assert m["goal_reached"] is True and m["collision"] is False
    assert m["min_separation_m"] >= m["safety_radius_m"] and m["containment_rate"] == 1.0

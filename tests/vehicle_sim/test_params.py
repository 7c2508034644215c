"""Parameter table and store."""

from __future__ import annotations

import math

import pytest

from vehicle_sim.latency import DelayConfig
from vehicle_sim.params import INTRUDER_KINDS, PARAM_SPECS, ParamStore

REQUIRED = [
    "SYSID_THISMAV",
    "SIM_LAT_UP_MS",
    "SIM_LAT_DN_MS",
    "SIM_JITTER_MS",
    "SIM_LOSS_UP",
    "SIM_LOSS_DN",
    "SIM_REORDER",
    "SIM_INTR_KIND",
    "SIM_INTR_SPEED",
    "SIM_POS_NOISE",
    "FS_GCS_TIMEOUT",
    "FS_SP_TIMEOUT",
]


def test_table_has_the_issue_parameters_with_valid_names() -> None:
    names = [p.name for p in PARAM_SPECS]
    assert len(set(names)) == len(names)
    for name in REQUIRED:
        assert name in names
    assert all(len(n) <= 16 for n in names)


def test_defaults_and_indices() -> None:
    ps = ParamStore()
    assert ps.count == len(PARAM_SPECS)
    for i, spec in enumerate(PARAM_SPECS):
        assert ps.name_at(i) == spec.name and ps.index_of(spec.name) == i
        assert ps.get(spec.name) == spec.default
    assert ps.index_of("NOPE") is None
    with pytest.raises(IndexError):
        ps.name_at(ps.count)


@pytest.mark.parametrize(
    ("name", "value", "accepted", "stored"),
    [
        ("SIM_LAT_UP_MS", 120.0, True, 120.0),
        ("SIM_LAT_UP_MS", -1.0, False, 0.0),
        ("SIM_LOSS_DN", 100.0, True, 100.0),
        ("SIM_LOSS_DN", 100.5, False, 0.0),
        ("SIM_REORDER", 0.7, True, 1.0),  # integer: rounded
        ("SIM_JITTER_MS", math.nan, False, 0.0),
        ("SIM_JITTER_MS", math.inf, False, 0.0),
        ("UNKNOWN_PARAM", 1.0, False, None),
    ],
)
def test_set(name: str, value: float, accepted: bool, stored: float | None) -> None:
    ps = ParamStore()
    v0 = ps.version
    assert ps.set(name, value) is accepted
    if stored is not None:
        assert ps.get(name) == stored
    assert ps.version == v0 + (1 if accepted else 0)


def test_overrides_and_link_configs() -> None:
    ps = ParamStore(
        {
            "SIM_LAT_UP_MS": 100,
            "SIM_LAT_DN_MS": 200,
            "SIM_JITTER_MS": 5,
            "SIM_LOSS_UP": 1,
            "SIM_LOSS_DN": 2,
            "SIM_REORDER": 1,
        }
    )
    assert ps.uplink_config() == DelayConfig(delay_ms=100, jitter_ms=5, loss_pct=1, reorder=True)
    assert ps.downlink_config() == DelayConfig(delay_ms=200, jitter_ms=5, loss_pct=2, reorder=True)
    with pytest.raises(ValueError):
        ParamStore({"SIM_LAT_UP_MS": -5})
    with pytest.raises(ValueError):
        ParamStore({"BOGUS": 1})


def test_intruder_kind() -> None:
    for i, kind in enumerate(INTRUDER_KINDS):
        assert ParamStore({"SIM_INTR_KIND": i}).intruder_kind() == kind

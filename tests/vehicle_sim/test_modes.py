"""Mode encodings: our FlightMode <-> PX4 / ArduCopter (base_mode, custom_mode)."""

from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from vehicle_sim.autopilot import FlightMode
from vehicle_sim.modes import (
    decode_do_set_mode,
    decode_mode,
    encode_mode,
    mav_autopilot,
    mode_name,
    px4_custom_mode,
    setpoint_timeout_s,
)

M = mavlink2

# (kind, mode, custom_mode, firmware name) -- numbers from px4_custom_mode.h / ArduCopter mode.h
ENCODINGS = [
    ("px4", FlightMode.GUIDED, 393216, "OFFBOARD"),
    ("px4", FlightMode.HOLD, (4 << 16) | (3 << 24), "AUTO.LOITER"),
    ("px4", FlightMode.LAND, (4 << 16) | (6 << 24), "AUTO.LAND"),
    ("px4", FlightMode.TAKEOFF, (4 << 16) | (2 << 24), "AUTO.TAKEOFF"),
    ("px4", FlightMode.AUTO, (4 << 16) | (4 << 24), "AUTO.MISSION"),
    ("px4", FlightMode.BRAKE, (4 << 16) | (3 << 24), "AUTO.LOITER"),
    ("px4", FlightMode.STANDBY, 3 << 16, "POSCTL"),
    ("ardupilot", FlightMode.GUIDED, 4, "GUIDED"),
    ("ardupilot", FlightMode.HOLD, 5, "LOITER"),
    ("ardupilot", FlightMode.LAND, 9, "LAND"),
    ("ardupilot", FlightMode.BRAKE, 17, "BRAKE"),
    ("ardupilot", FlightMode.TAKEOFF, 4, "GUIDED"),
    ("ardupilot", FlightMode.AUTO, 3, "AUTO"),
    ("ardupilot", FlightMode.STANDBY, 0, "STABILIZE"),
]

# modes whose encoding is shared with another one decode to that other one
ALIASES = {
    ("px4", FlightMode.BRAKE): FlightMode.HOLD,
    ("ardupilot", FlightMode.TAKEOFF): FlightMode.GUIDED,
}


@pytest.mark.parametrize(("kind", "mode", "custom", "name"), ENCODINGS)
@pytest.mark.parametrize("armed", [False, True])
def test_encode_decode(kind: str, mode: FlightMode, custom: int, name: str, armed: bool) -> None:
    enc = encode_mode(kind, mode, armed=armed)  # type: ignore[arg-type]
    assert enc.custom_mode == custom
    assert enc.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert bool(enc.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED) == armed
    assert mode_name(kind, custom) == name  # type: ignore[arg-type]
    back = decode_mode(kind, enc.base_mode, enc.custom_mode)  # type: ignore[arg-type]
    assert back == ALIASES.get((kind, mode), mode)


def test_every_mode_has_an_encoding() -> None:
    for kind in ("px4", "ardupilot"):
        for mode in FlightMode:
            encode_mode(kind, mode, armed=False)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("kind", "base", "custom", "expected"),
    [
        ("px4", 1, px4_custom_mode(2), FlightMode.STANDBY),  # ALTCTL
        ("px4", 1, px4_custom_mode(4, 1), FlightMode.HOLD),  # AUTO.READY
        ("px4", 1, px4_custom_mode(4, 5), None),  # AUTO.RTL: not ours
        ("px4", 1, px4_custom_mode(5), None),  # ACRO
        ("px4", 0, 393216, None),  # CUSTOM_MODE_ENABLED missing
        ("ardupilot", 1, 16, FlightMode.HOLD),  # POSHOLD
        ("ardupilot", 1, 2, FlightMode.STANDBY),  # ALT_HOLD
        ("ardupilot", 1, 6, None),  # RTL
        ("ardupilot", 1, 999, None),
    ],
)
def test_decode_other_firmware_modes(
    kind: str, base: int, custom: int, expected: FlightMode | None
) -> None:
    assert decode_mode(kind, base, custom) == expected  # type: ignore[arg-type]


def test_do_set_mode_parameters() -> None:
    # MAVSDK -> PX4: param1 base mode, param2 main, param3 sub
    assert decode_do_set_mode("px4", 1, 6, 0) == FlightMode.GUIDED
    assert decode_do_set_mode("px4", 1, 4, 3) == FlightMode.HOLD
    assert decode_do_set_mode("px4", 1, 4, 6) == FlightMode.LAND
    # ArduPilot: param2 is the mode number
    assert decode_do_set_mode("ardupilot", 1, 4, 0) == FlightMode.GUIDED
    assert decode_do_set_mode("ardupilot", 1, 9, 0) == FlightMode.LAND
    assert decode_do_set_mode("px4", float("nan"), 6, 0) is None


def test_firmware_constants() -> None:
    assert mav_autopilot("px4") == 12 and mav_autopilot("ardupilot") == 3
    assert setpoint_timeout_s("px4") == 1.0 and setpoint_timeout_s("ardupilot") == 3.0
    with pytest.raises(ValueError):
        mav_autopilot("inav")  # type: ignore[arg-type]

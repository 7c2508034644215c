"""The simulator's MAVLink parameters: a typed table and a small mutable store.

Names follow ArduPilot SITL's ``SIM_*`` style (``SIM_LAT_UP_MS`` etc. are our
own names for what SITL does not offer: per-direction link latency). Values
travel as MAV_PARAM_TYPE_REAL32 in PARAM_VALUE (the MAVLink parameter
protocol, https://mavlink.io/en/services/parameter.html).

Two kinds of parameters:

* run-time: ``SIM_LAT_UP_MS``, ``SIM_LAT_DN_MS``, ``SIM_JITTER_MS``,
  ``SIM_LOSS_UP``, ``SIM_LOSS_DN``, ``SIM_REORDER``, ``SIM_DUP_PCT`` (the delay
  lines, applied to datagrams pushed after the change), ``SIM_CUT_S`` (a link
  cut of that many simulation seconds, both directions, see
  :class:`~vehicle_sim.latency.DelayLine`) and ``SIM_POS_NOISE`` (telemetry
  noise, applied from the next message), ``SIM_ADSB_OUT``/``SIM_ADSB_HZ``
  (ADS-B traffic reports of the other vehicles, controlled vehicles only),
  ``SIM_TELEM_OFF`` (stream silence), ``SIM_EKF_DELAY_S`` (no position before it) and
  ``SIM_NO_LOCAL`` (global positions only), read at every stream poll;
* start-up: ``SYSID_THISMAV``, ``SIM_INTR_*`` (``SIM_INTR_DELAY_S`` holds the
  intruder at its start for that many simulation seconds, so one process can
  give a timed encounter after the controlled vehicle's take-off;
  ``SIM_INTR_PATH`` picks the waypoints), ``FS_*``, ``SIM_SPEEDUP`` --
  read when the vehicle is built; a PARAM_SET stores and reports the value,
  which takes effect at the next start (as ArduPilot's "reboot required"
  parameters). Give them at start with ``delaygcs sim --param NAME=VALUE``.

A PARAM_SET outside ``[min_value, max_value]`` (or non-finite) is refused:
the value stays and the reply reports it, as PX4 does.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

from gcs import thesis
from vehicle_sim.latency import DelayConfig


@dataclass(frozen=True, kw_only=True)
class ParamSpec:
    """One parameter: name (<= 16 chars), default, range, unit and meaning."""

    name: str
    default: float
    min_value: float
    max_value: float
    unit: str
    description: str
    integer: bool = False
    runtime: bool = False

    def __post_init__(self) -> None:
        if not 0 < len(self.name) <= 16 or not self.name.isascii():
            raise ValueError(f"parameter name must be 1..16 ASCII characters: {self.name!r}")
        if not self.min_value <= self.default <= self.max_value:
            raise ValueError(f"{self.name}: default {self.default} outside its range")


INTRUDER_KINDS: tuple[str, ...] = ("waypoints", "line", "circle", "random")
"""SIM_INTR_KIND values, by index."""

INTRUDER_PATHS: tuple[str, ...] = ("thesis", "tracking", "multi")
"""SIM_INTR_PATH values, by index: whose waypoints (and, for tracking, cruise speed) it flies."""


def _choice_param(name: str, choices: tuple[str, ...], description: str) -> ParamSpec:
    """An integer parameter that picks one of ``choices`` by index (default: the first)."""
    return ParamSpec(
        name=name,
        default=0,
        min_value=0,
        max_value=len(choices) - 1,
        unit="",
        description=description,
        integer=True,
    )


PARAM_SPECS: tuple[ParamSpec, ...] = (
    ParamSpec(
        name="SYSID_THISMAV",
        default=1,
        min_value=1,
        max_value=255,
        unit="",
        description="MAVLink system id of this vehicle",
        integer=True,
    ),
    ParamSpec(
        name="SIM_LAT_UP_MS",
        default=0,
        min_value=0,
        max_value=10000,
        unit="ms",
        description="uplink (GCS->vehicle) latency",
        runtime=True,
    ),
    ParamSpec(
        name="SIM_LAT_DN_MS",
        default=0,
        min_value=0,
        max_value=10000,
        unit="ms",
        description="downlink (vehicle->GCS) latency",
        runtime=True,
    ),
    ParamSpec(
        name="SIM_JITTER_MS",
        default=0,
        min_value=0,
        max_value=5000,
        unit="ms",
        description="extra uniform delay U[0, J] per datagram, both directions",
        runtime=True,
    ),
    ParamSpec(
        name="SIM_LOSS_UP",
        default=0,
        min_value=0,
        max_value=100,
        unit="%",
        description="uplink datagram loss",
        runtime=True,
    ),
    ParamSpec(
        name="SIM_LOSS_DN",
        default=0,
        min_value=0,
        max_value=100,
        unit="%",
        description="downlink datagram loss",
        runtime=True,
    ),
    ParamSpec(
        name="SIM_REORDER",
        default=0,
        min_value=0,
        max_value=1,
        unit="",
        description="1: jitter may reorder datagrams; 0: FIFO",
        integer=True,
        runtime=True,
    ),
    ParamSpec(
        name="SIM_DUP_PCT",
        default=0,
        min_value=0,
        max_value=100,
        unit="%",
        description="probability that a datagram is delivered twice, both directions",
        runtime=True,
    ),
    ParamSpec(
        name="SIM_CUT_S",
        default=0,
        min_value=0,
        max_value=3600,
        unit="s",
        description="a change to T > 0 cuts the link (both directions drop everything) "
        "for T simulation s from the next datagram, then restores it; set 0 and T "
        "again to cut again",
        runtime=True,
    ),
    ParamSpec(
        name="SIM_POS_NOISE",
        default=0,
        min_value=0,
        max_value=10,
        unit="m",
        description="radius of the uniform-in-ball noise on reported position (the GCS's "
        "delayed-output estimator with --position-noise-m of the same value is the matching pair)",
        runtime=True,
    ),
    ParamSpec(
        name="SIM_ADSB_OUT",
        default=0,
        min_value=0,
        max_value=1,
        unit="",
        description="controlled vehicle: 1 reports the other simulated vehicles as "
        "ADSB_VEHICLE traffic (vehicle_sim.adsb); 0 off",
        integer=True,
        runtime=True,
    ),
    ParamSpec(
        name="SIM_ADSB_HZ",
        default=4,
        min_value=0.1,
        max_value=20,
        unit="Hz",
        description="rate of the ADSB_VEHICLE reports (simulation time)",
        runtime=True,
    ),
    ParamSpec(
        name="SIM_TELEM_OFF",
        default=0,
        min_value=0,
        max_value=1,
        unit="",
        description="1: no telemetry streams (the vehicle still flies and answers); "
        "an intruder then is seen only as ADS-B traffic",
        integer=True,
        runtime=True,
    ),
    _choice_param(
        "SIM_INTR_KIND",
        INTRUDER_KINDS,
        "intruder path: 0 waypoints, 1 line, 2 circle, 3 random",
    ),
    _choice_param(
        "SIM_INTR_PATH",
        INTRUDER_PATHS,
        "intruder waypoints: 0 the thesis encounter (Table 3.1), "
        "1 the tracking scenario's open S (gcs.experiments.loop), 2 the multi-intruder "
        "encounter (vehicle_sim.scenarios.multi_intruder_specs, by intruder order)",
    ),
    ParamSpec(
        name="SIM_INTR_DELAY_S",
        default=0,
        min_value=0,
        max_value=3600,
        unit="s",
        description="intruder hovers at its start this long (simulation s), then flies",
    ),
    ParamSpec(
        name="SIM_INTR_SPEED",
        default=thesis.INTRUDER_CRUISE_M_S,
        min_value=0.1,
        max_value=20,
        unit="m/s",
        description="intruder cruise speed",
    ),
    ParamSpec(
        name="SIM_EKF_DELAY_S",
        default=0,
        min_value=0,
        max_value=600,
        unit="s",
        description="no position (LOCAL_POSITION_NED, GLOBAL_POSITION_INT) and no origin "
        "(GPS_GLOBAL_ORIGIN, HOME_POSITION) for this long after start (simulation s), as an "
        "autopilot's EKF before it converges (ArduCopter SITL: about 42 s)",
    ),
    ParamSpec(
        name="SIM_NO_LOCAL",
        default=0,
        min_value=0,
        max_value=1,
        unit="",
        description="1: a vehicle without a local frame: no LOCAL_POSITION_NED, "
        "GPS_GLOBAL_ORIGIN or HOME_POSITION, its position only in GLOBAL_POSITION_INT",
    ),
    ParamSpec(
        name="SIM_SPEEDUP",
        default=1,
        min_value=0.01,
        max_value=100,
        unit="",
        description="simulation speed-up factor (read-only at run time)",
    ),
    ParamSpec(
        name="SYSID_MYGCS",
        default=255,
        min_value=1,
        max_value=255,
        integer=True,
        unit="",
        description="the ground station's sysid: ArduPilot kind, only its heartbeats feed the "
        "GCS failsafe; SETUP_SIGNING only from it (both kinds)",
    ),
    _choice_param(
        "SYSID_ENFORCE",
        ("off", "on"),
        "1: commands, setpoints and parameter writes only from SYSID_MYGCS "
        "(ArduPilot's SYSID_ENFORCE)",
    ),
    ParamSpec(
        name="FS_GCS_TIMEOUT",
        default=3,
        min_value=0.1,
        max_value=120,
        unit="s",
        description="GCS heartbeat loss before the failsafe holds",
    ),
    ParamSpec(
        name="FS_GCS_LAND_S",
        default=5,
        min_value=0,
        max_value=600,
        unit="s",
        description="hold this long after GCS loss, then land",
    ),
    ParamSpec(
        name="FS_SP_TIMEOUT",
        default=1,
        min_value=0.05,
        max_value=60,
        unit="s",
        description="setpoint stream loss in GUIDED/OFFBOARD before hold "
        "(default by firmware: PX4 1 s, ArduPilot 3 s)",
    ),
)

_BY_NAME: dict[str, int] = {p.name: i for i, p in enumerate(PARAM_SPECS)}


class ParamStore:
    """Current values of :data:`PARAM_SPECS` (mutable: the vehicle's parameter memory).

    Parameters
    ----------
    overrides : mapping of str to float, optional
        Start values replacing defaults; unknown names or out-of-range values
        raise ``ValueError``.
    """

    def __init__(self, overrides: Mapping[str, float] | None = None) -> None:
        self._values = [float(p.default) for p in PARAM_SPECS]
        self.version = 0
        """Incremented on every accepted change (runners poll it)."""
        for name, value in (overrides or {}).items():
            if name not in _BY_NAME:
                raise ValueError(f"unknown parameter {name!r}")
            if not self.set(name, value):
                spec = PARAM_SPECS[_BY_NAME[name]]
                raise ValueError(f"{name}={value!r} outside [{spec.min_value}, {spec.max_value}]")

    @property
    def count(self) -> int:
        """Number of parameters (PARAM_VALUE.param_count)."""
        return len(PARAM_SPECS)

    def index_of(self, name: str) -> int | None:
        """Index of ``name`` or None if unknown."""
        return _BY_NAME.get(name)

    def name_at(self, index: int) -> str:
        """Name of the parameter at ``index`` (IndexError if out of range)."""
        if not 0 <= index < len(PARAM_SPECS):
            raise IndexError(f"parameter index {index} out of range")
        return PARAM_SPECS[index].name

    def is_integer(self, index: int) -> bool:
        """Whether the parameter at ``index`` is declared an integer (PARAM_VALUE type INT32)."""
        return PARAM_SPECS[index].integer

    def get(self, name: str) -> float:
        """Value of ``name`` (KeyError if unknown)."""
        return self._values[_BY_NAME[name]]

    def set(self, name: str, value: float) -> bool:
        """Set ``name``; False (value unchanged) if unknown, non-finite or out of range.

        Integer parameters are rounded to the nearest integer.
        """
        i = _BY_NAME.get(name)
        if i is None:
            return False
        spec = PARAM_SPECS[i]
        v = float(value)
        if not math.isfinite(v) or not spec.min_value <= v <= spec.max_value:
            return False
        if spec.integer:
            v = float(round(v))
        if v != self._values[i]:
            self._values[i] = v
            self.version += 1
        return True

    def items(self) -> list[tuple[str, float]]:
        """All ``(name, value)`` pairs in index order."""
        return [(p.name, v) for p, v in zip(PARAM_SPECS, self._values, strict=True)]

    def uplink_config(self) -> DelayConfig:
        """Delay line of the GCS->vehicle direction."""
        return self._delay_config("SIM_LAT_UP_MS", "SIM_LOSS_UP")

    def downlink_config(self) -> DelayConfig:
        """Delay line of the vehicle->GCS direction."""
        return self._delay_config("SIM_LAT_DN_MS", "SIM_LOSS_DN")

    def _delay_config(self, delay_param: str, loss_param: str) -> DelayConfig:
        """One direction's delay line: its own delay and loss, the jitter etc. both share."""
        return DelayConfig(
            delay_ms=self.get(delay_param),
            jitter_ms=self.get("SIM_JITTER_MS"),
            loss_pct=self.get(loss_param),
            reorder=self.get("SIM_REORDER") >= 0.5,
            dup_pct=self.get("SIM_DUP_PCT"),
            cut_s=self.get("SIM_CUT_S"),
        )

    def intruder_path(self) -> str:
        """SIM_INTR_PATH as a name of :data:`INTRUDER_PATHS`."""
        return INTRUDER_PATHS[int(self.get("SIM_INTR_PATH"))]

    def intruder_kind(self) -> str:
        """SIM_INTR_KIND as the IntruderBehaviour kind name."""
        return INTRUDER_KINDS[int(self.get("SIM_INTR_KIND"))]

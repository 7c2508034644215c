"""Ground truth of the simulated vehicles as JSON Lines, for evaluating the GCS.

One line per vehicle per sample::

    {"t_unix": 1765700000.123456, "t_sim": 12.345, "sysid": 2,
     "pos_ned_m": [n, e, d], "vel_ned_m_s": [...], "acc_ned_m_s2": [...],
     "quat_wxyz": [w, x, y, z], "origin": {"lat_deg": ..., "lon_deg": ..., "alt_m": ...}}

Positions are in the vehicle's own local NED frame, whose WGS84 origin is ``origin``
(its home: what it reports in GPS_GLOBAL_ORIGIN), so vehicles of different homes can
be compared in one frame (:meth:`gcs.experiments.evaluate.TruthTable.in_frame`).

``t_unix`` is the wall-clock time of the sample (s), ``t_sim`` the
simulation time (s, the vehicle's ``time_boot_ms`` / 1000), so truth joins
GCS logs on ``t_unix``. Values are the plant's true state (no telemetry
noise). :func:`truth_record` is pure; :class:`TruthWriter` owns the file.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, TextIO

from gcs.geo import Home
from vehicle_sim.physics import BodyState


def truth_record(
    *, t_unix: float, t_sim: float, sysid: int, body: BodyState, origin: Home
) -> dict[str, Any]:
    """One ground-truth sample as a JSON-ready dict (keys in the module notes)."""
    return {
        "t_unix": round(float(t_unix), 6),
        "t_sim": round(float(t_sim), 6),
        "sysid": int(sysid),
        "pos_ned_m": [float(v) for v in body.pos_ned_m],
        "vel_ned_m_s": [float(v) for v in body.vel_ned_m_s],
        "acc_ned_m_s2": [float(v) for v in body.acc_ned_m_s2],
        "quat_wxyz": [float(v) for v in body.quat_wxyz],
        "origin": {"lat_deg": origin.lat_deg, "lon_deg": origin.lon_deg, "alt_m": origin.alt_m},
    }


class TruthWriter:
    """Appends truth records to a JSON Lines file, flushing every ``flush_every_s`` of wall time.

    Parameters
    ----------
    path : str or Path
        File to create (truncated if it exists).
    flush_every_s : float
        Wall-clock interval between flushes, s (a crash loses at most this much).
    """

    def __init__(self, path: str | Path, *, flush_every_s: float = 0.2) -> None:
        self.path = Path(path)
        self._fh: TextIO = self.path.open("w", encoding="utf-8")
        self._flush_every_s = flush_every_s
        self._last_flush_unix = -float("inf")
        self.lines = 0

    def write(self, record: dict[str, Any], *, now_unix_s: float) -> None:
        """Write one record; flush if the last flush is older than ``flush_every_s``."""
        self._fh.write(json.dumps(record, allow_nan=False) + "\n")
        self.lines += 1
        if now_unix_s - self._last_flush_unix >= self._flush_every_s:
            self._fh.flush()
            self._last_flush_unix = now_unix_s

    def close(self) -> None:
        """Flush and close the file."""
        if not self._fh.closed:
            self._fh.flush()
            self._fh.close()

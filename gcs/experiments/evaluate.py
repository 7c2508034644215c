r"""Join a mission's step log with the simulator's truth on Unix time.

Inputs are the GCS's JSON Lines step log (:mod:`gcs.steplog`, written by
``delaygcs run --log-dir``) and the simulator's truth log
(:mod:`vehicle_sim.truth`, ``delaygcs sim --truth``). The truth of each
vehicle is interpolated linearly in time at the instants the log names
(sampled at 50 Hz, the interpolation error of a trajectory with acceleration
:math:`\le a` is at most :math:`a\,h^2/8`, h = 0.02 s: below 0.1 mm for our
airframes). The truth is in each vehicle's own local frame; once the step log says
which frame it is in (its ``frame``: the mission frame, :mod:`gcs.link.world`), every
vehicle's truth is placed in that frame first (:meth:`TruthTable.in_frame`). Metrics:

* ``containment_rate``: the fraction of predicted position sets
  (``predicted_sets[i]``, ellipsoids :math:`\{p : (p-c)^T Q^+ (p-c) \le 1\}`)
  that hold the intruder's true position at the instant they predict
  (``t_unix``); ``sets_evaluated`` of them, over ``steps_evaluated`` steps;
* ``min_separation_m``: the smallest true distance between the controlled
  vehicle and an intruder during the logged mission, ``collision`` when it is
  below :data:`COLLISION_DISTANCE_M`; beside them what the GCS measured:
  ``measured_min_separation_m`` (the step log's ``separation_m``),
  ``measured_collision``, and ``measured_below_safety_radius_steps`` (steps whose
  ``below_safety_radius`` names an intruder);
* ``own_prediction_error_m_mean`` / ``_max``: the GCS's prediction of its own
  vehicle at the command's effect instant against the truth;
* ``own_measurement_error_m_max``: the newest own measurement against the
  truth at the time the GCS believes it was taken (tests the timestamps);
* ``downlink_delay_error_ms``: the median measured downlink delay minus the
  injected one (``--downlink-ms``), or None without it.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np

from gcs import thesis
from gcs.geo import Home, change_origin

COLLISION_DISTANCE_M = thesis.COLLISION_DISTANCE_M
"""Centre-to-centre distance below which two of our airframes touch, m
(:data:`gcs.thesis.COLLISION_DISTANCE_M`)."""


class TruthTable:
    """Each vehicle's true positions, sorted by Unix time, for interpolation.

    Parameters
    ----------
    records : iterable of mapping
        Truth lines with ``t_unix`` (s), ``sysid`` and ``pos_ned_m`` (3,), each in its
        vehicle's local frame, and that frame's ``origin`` when known
        (:mod:`vehicle_sim.truth`).
    """

    def __init__(self, records: Iterable[Mapping[str, Any]]) -> None:
        rows: dict[int, list[tuple[float, float, float, float]]] = {}
        self.origins: dict[int, Home] = {}
        """Each vehicle's frame origin, where the truth says it."""
        for r in records:
            p = r["pos_ned_m"]
            sysid = int(r["sysid"])
            rows.setdefault(sysid, []).append(
                (float(r["t_unix"]), float(p[0]), float(p[1]), float(p[2]))
            )
            if "origin" in r and sysid not in self.origins:
                self.origins[sysid] = Home(**r["origin"])
        self._t: dict[int, np.ndarray] = {}
        self._p: dict[int, np.ndarray] = {}
        for sysid, lst in rows.items():
            arr = np.array(sorted(lst))
            self._t[sysid] = arr[:, 0]
            self._p[sysid] = arr[:, 1:]

    def in_frame(self, origin: Home) -> TruthTable:
        """The same truth with every vehicle of known origin placed in the local frame about
        ``origin`` (a mission frame, :mod:`gcs.link.world`).

        :func:`gcs.geo.change_origin` between two fixed origins is affine
        (north and down shift, east shifts and scales by the ratio of the origins'
        latitude cosines), so the whole track is mapped by the images of 0 and the
        unit vectors.
        """
        out = TruthTable(())
        out.origins = {s: origin for s in self.origins}
        out._t = dict(self._t)
        out._p = dict(self._p)
        for sysid, src in self.origins.items():
            shift = change_origin(np.zeros(3), src, origin)
            linear = np.column_stack(
                [change_origin(np.eye(3)[i], src, origin) - shift for i in range(3)]
            )
            out._p[sysid] = self._p[sysid] @ linear.T + shift
        return out

    def sysids(self) -> list[int]:
        """Vehicles in the truth."""
        return sorted(self._t)

    def times(self, sysid: int) -> np.ndarray:
        """Sample times of ``sysid``, (n,) Unix s."""
        return self._t[sysid]

    def position(self, sysid: int, t_unix: np.ndarray | float) -> np.ndarray:
        """True position(s) at ``t_unix``, (3,) or (k, 3) NED m; NaN outside the sampled span."""
        t = np.atleast_1d(np.asarray(t_unix, dtype=float))
        if sysid not in self._t:
            out = np.full((t.size, 3), np.nan)
        else:
            ts, ps = self._t[sysid], self._p[sysid]
            out = np.column_stack([np.interp(t, ts, ps[:, i]) for i in range(3)])
            out[(t < ts[0]) | (t > ts[-1])] = np.nan
        return out[0] if np.ndim(t_unix) == 0 else out


def evaluate(
    steps: Iterable[Mapping[str, Any]],
    truth: TruthTable,
    *,
    downlink_ms: float | None = None,
    tol: float = 1e-6,
) -> dict[str, Any]:
    """Join step records with the truth (see the module docstring for the metrics).

    Parameters
    ----------
    steps : iterable of mapping
        Step-log records.
    truth : TruthTable
    downlink_ms : float, optional
        The injected downlink delay, ms.
    tol : float
        Relative tolerance of the membership test (:meth:`gcs.core.sets.Ellipsoid.contains`).
    """
    from gcs.core.sets import Ellipsoid

    contained = checked = steps_eval = 0
    own_sysid: int | None = None
    intr_sysids: set[int] = set()
    t_steps: list[float] = []
    pred_err: list[float] = []
    meas_err: list[float] = []
    downlink: list[float] = []
    measured_sep: list[float] = []
    measured_below = 0
    in_frame = False
    for rec in steps:
        frame = rec.get("frame")
        if frame is not None and not in_frame:
            # the step log's positions are in the mission frame: so is the truth from here on
            o = frame["origin"]
            truth = truth.in_frame(
                Home(lat_deg=o["lat_deg"], lon_deg=o["lon_deg"], alt_m=o["alt_amsl_m"])
            )
            in_frame = True
        t_steps.append(float(rec["t_unix"]))
        own = rec.get("own") or {}
        if "sysid" in own:
            own_sysid = int(own["sysid"])
        any_set = False
        for ps in rec.get("predicted_sets") or []:
            sysid = int(ps["sysid"])
            intr_sysids.add(sysid)
            p_true = truth.position(sysid, float(ps["t_unix"]))
            if not np.all(np.isfinite(p_true)):
                continue
            ell = Ellipsoid(center=np.asarray(ps["center_ned_m"]), shape=np.asarray(ps["shape_m2"]))
            checked += 1
            contained += bool(ell.contains(p_true, tol=tol))
            any_set = True
        steps_eval += any_set
        if own_sysid is not None:
            op = rec.get("own_predicted")
            if op is not None:
                p_true = truth.position(own_sysid, float(op["t_unix"]))
                if np.all(np.isfinite(p_true)):
                    pred_err.append(float(np.linalg.norm(np.asarray(op["pos_ned_m"]) - p_true)))
            t_own = own.get("meas_step_t_unix", own.get("t_unix"))  # the instant pos is for
            if t_own is not None and "pos_ned_m" in own:
                p_true = truth.position(own_sysid, float(t_own))
                if np.all(np.isfinite(p_true)):
                    meas_err.append(float(np.linalg.norm(np.asarray(own["pos_ned_m"]) - p_true)))
        if rec.get("separation_m") is not None:
            measured_sep.append(float(rec["separation_m"]))
        measured_below += bool(rec.get("below_safety_radius"))
        d_ms = (rec.get("delays") or {}).get("downlink_ms")
        if d_ms is not None:
            downlink.append(float(d_ms))
    min_sep = _min_separation(truth, own_sysid, sorted(intr_sysids), t_steps)
    measured_dl = float(np.median(downlink)) if downlink else None
    return {
        "containment_rate": contained / checked if checked else None,
        "sets_evaluated": checked,
        "steps_evaluated": steps_eval,
        "steps_logged": len(t_steps),
        "min_separation_m": min_sep,
        "collision": None if min_sep is None else bool(min_sep < COLLISION_DISTANCE_M),
        "measured_min_separation_m": min(measured_sep) if measured_sep else None,
        "measured_collision": (
            bool(min(measured_sep) < COLLISION_DISTANCE_M) if measured_sep else None
        ),
        "measured_below_safety_radius_steps": measured_below,
        "own_prediction_error_m_mean": float(np.mean(pred_err)) if pred_err else None,
        "own_prediction_error_m_max": float(np.max(pred_err)) if pred_err else None,
        "own_measurement_error_m_max": float(np.max(meas_err)) if meas_err else None,
        "downlink_delay_measured_ms": measured_dl,
        "downlink_delay_error_ms": (
            None if measured_dl is None or downlink_ms is None else measured_dl - downlink_ms
        ),
    }


def _min_separation(
    truth: TruthTable, own: int | None, intruders: list[int], t_steps: list[float]
) -> float | None:
    """Smallest true distance over the truth samples of ``own`` within the logged span."""
    if own is None or own not in truth.sysids() or not t_steps:
        return None
    ts = truth.times(own)
    ts = ts[(ts >= min(t_steps)) & (ts <= max(t_steps))]
    if ts.size == 0:
        return None
    p_own = truth.position(own, ts)
    best = math.inf
    for sid in intruders:
        d = np.linalg.norm(p_own - truth.position(sid, ts), axis=1)
        d = d[np.isfinite(d)]
        if d.size:
            best = min(best, float(d.min()))
    return best if math.isfinite(best) else None

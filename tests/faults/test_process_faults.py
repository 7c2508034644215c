"""Process faults (issue 8): ``delaygcs serve`` killed with SIGKILL mid-mission.

Real ``delaygcs sim`` (truth log) and ``delaygcs serve`` subprocesses on 127.0.0.1,
reusing the API test stack (tests/api/conftest.py); tests/api/test_e2e.py checks the
``aborted`` status after a restart on its own stack, this test adds what the vehicles
do while no GCS runs, the step log and .tlog read back whole, and a new mission.

* the controlled vehicle, without setpoints, holds (setpoint timeout 1 s), then on
  GCS-heartbeat loss (``FS_GCS_TIMEOUT`` 3 s) holds, and lands ``FS_GCS_LAND_S`` later:
  the truth log shows a small position change during the hold, then a descent;
* restarted on the same data dir, the mission is ``aborted``; every complete line of
  its step log parses and the steps are consecutive; pymavlink reads its .tlog up to
  the kill; ``POST /missions`` answers 201 again.
"""

from __future__ import annotations

import json
import signal
import time
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest
from pymavlink import mavutil

from bench.stack import vehicles_heard
from gcs.steplog import read_jsonl
from tests.api.conftest import running_stack, wait_until

pytestmark = [pytest.mark.integration, pytest.mark.slow]

LAND_AFTER_S = 2.0
"""FS_GCS_LAND_S of the test vehicle: hold this long after GCS loss, then land."""


def _truth_own(path: Path) -> tuple[np.ndarray, np.ndarray]:
    rec = [r for r in read_jsonl(path) if r["sysid"] == 1]
    return np.array([r["t_unix"] for r in rec]), np.array([r["pos_ned_m"] for r in rec])


def _status(c: httpx.Client, mid: str) -> dict[str, Any]:
    r = c.get(f"/missions/{mid}")
    assert r.status_code == 200, r.text
    return dict(r.json())


def _post_avoidance(c: httpx.Client) -> str:
    """``POST /missions``: vehicle 1 avoiding 2; the new mission's id."""
    r = c.post(
        "/missions", json={"kind": "avoidance", "controlled_sysid": 1, "intruder_sysids": [2]}
    )
    assert r.status_code == 201, r.text
    return str(r.json()["id"])


def test_sigkill_mid_mission_vehicle_holds_then_lands_and_restart_is_clean(
    tmp_path: Path,
) -> None:
    truth = tmp_path / "truth.jsonl"
    data_dir = tmp_path / "data"
    with running_stack(
        data_dir,
        "--truth",
        str(truth),
        "--param",
        f"FS_GCS_LAND_S={LAND_AFTER_S:g}",
        "--param",
        "SIM_INTR_DELAY_S=30",
    ) as st:
        with st.client() as c:
            mid = _post_avoidance(c)
            wait_until(lambda: _status(c, mid)["metrics"]["step"] >= 30, 45, "30 steps")
        st.serve.proc.send_signal(signal.SIGKILL)
        st.serve.proc.wait(10)
        t_kill = time.time()

        # no GCS at all now: watch the vehicle in the truth log until it is down (and,
        # 2 s on the ground later, disarmed)
        def landed() -> bool:
            t, p = _truth_own(truth)
            down = (t > t_kill + 3.0) & (p[:, 2] > -0.05)
            return bool(down.any() and t[-1] > t[down][0] + 2.5)

        wait_until(landed, 45, "the controlled vehicle to land", 0.5)
        t, p = _truth_own(truth)
        # the failsafe chain: setpoint timeout (1 s) -> hold; GCS heartbeat lost (3 s)
        # -> hold; FS_GCS_LAND_S later -> land
        hold = (t > t_kill + 2.0) & (t < t_kill + 3.0 + LAND_AFTER_S - 0.2)
        assert hold.sum() > 50
        drift_m = float(np.linalg.norm(p[hold] - p[hold][0], axis=1).max())
        assert drift_m < 0.5, drift_m
        alt_hold_m = -float(p[hold][-1, 2])
        assert alt_hold_m > 5.0  # it held in the air
        after = t > t_kill + 3.0 + LAND_AFTER_S + 1.0
        assert np.all(np.diff(p[after, 2]) > -0.05)  # going down only
        t_low = float(t[(t > t_kill) & (p[:, 2] > -0.05)][0])

        # the logs, read back as the killed process left them
        mdir = data_dir / "missions" / mid
        raw = (mdir / "steps.jsonl").read_text(encoding="utf-8").split("\n")
        complete = raw[:-1]  # the text after the last newline may be torn
        recs = [json.loads(line) for line in complete]
        assert len(recs) >= 30
        steps = [r["step"] for r in recs]
        assert steps == list(range(steps[0], steps[0] + len(steps)))
        assert recs[-1]["t_unix"] > t_kill - 1.0
        mlog = mavutil.mavlink_connection(str(mdir / "mission.tlog"))
        n_msgs, last_ts = 0, 0.0
        types: set[str] = set()
        while (msg := mlog.recv_match()) is not None:
            if msg.get_type() != "BAD_DATA":
                n_msgs += 1
                types.add(msg.get_type())
                last_ts = float(getattr(msg, "_timestamp", 0.0))
        mlog.close()
        assert n_msgs > 200 and last_ts > t_kill - 2.0
        assert {"LOCAL_POSITION_NED", "SET_POSITION_TARGET_LOCAL_NED", "HEARTBEAT"} <= types

        # restart on the same data dir
        st.start_serve()
        with st.client() as c:
            assert _status(c, mid)["status"] == "aborted"
            wait_until(lambda: vehicles_heard(c), 15, "both vehicles heard again")
            # posted at once: the runner sends a heartbeat before arming, so the vehicle's
            # GCS-loss failsafe (still dating from the killed process) does not hold it
            new_id = _post_avoidance(c)
            assert new_id != mid
            final = wait_until(
                lambda: (s := _status(c, new_id))["status"] != "pending" and s,
                40,
                "the new mission to leave pending",
            )
            assert final["status"] == "running", final
            assert c.post(f"/missions/{new_id}/stop", json={}).status_code == 200
        print(
            json.dumps(
                {
                    "hold_drift_m": drift_m,
                    "hold_alt_m": alt_hold_m,
                    "touchdown_after_kill_s": t_low - t_kill,
                    "steps_logged": len(recs),
                    "tlog_messages": n_msgs,
                    "tlog_last_before_kill_s": t_kill - last_ts,
                }
            )
        )

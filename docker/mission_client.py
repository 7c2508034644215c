"""One-shot SITL test of the compose stack: fly the thesis avoidance mission over the HTTP API.

Runs as the ``mission`` service of ``docker/docker-compose.yml`` (standard library only, so it
works in any image with Python >= 3.11)::

    python mission_client.py --api http://gcs:8000 --controlled-sysid 1 --intruder-sysid 2

Steps: wait for ``GET /health``; wait until ``GET /vehicles`` shows both systems fresh with a
position; ``POST /missions`` with ``kind=avoidance`` and ``--estimator`` (every other
field the API's defaults: Table 3.1 goal, the live horizon of the stopping time, safety radius
0.6 m); poll ``GET /missions/{id}`` until the status leaves ``pending``/``running``. With
``--truth`` files it then joins the mission's step log with the simulators' ground truth
(``delaygcs evaluate``) and judges collision on the truth.

Exit status: 0 only if the mission is ``completed`` and there was no collision (the smallest
separation the GCS measured, and with ``--truth`` the true one, is at least ``--collision-m``);
1 if it ended otherwise; 2 if the API or the vehicles never became ready, or the run timed out.
``DELAYGCS_API_TOKEN`` in the environment is sent as the bearer token.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
import urllib.error
import urllib.request
from typing import Any

ACTIVE = ("pending", "running")
COLLISION_DISTANCE_M = 0.45
"""Centre-to-centre distance below which two airframes touch, m (gcs.experiments.evaluate)."""


def say(text: str) -> None:
    """One line of progress on stdout (this script is a CLI, not library code)."""
    sys.stdout.write(f"mission: {text}\n")
    sys.stdout.flush()


def call(
    api: str, method: str, path: str, body: dict[str, Any] | None = None, timeout_s: float = 10.0
) -> tuple[int, Any]:
    """One JSON request; (HTTP status, decoded body). Network errors raise OSError."""
    headers = {"Accept": "application/json"}
    data = None
    if body is not None or method != "GET":  # the API takes state changes as JSON only
        data = json.dumps(body if body is not None else {}).encode()
        headers["Content-Type"] = "application/json"
    token = os.environ.get("DELAYGCS_API_TOKEN")
    if token:
        headers["Authorization"] = f"Bearer {token}"
    req = urllib.request.Request(api.rstrip("/") + path, data=data, headers=headers, method=method)
    try:
        with urllib.request.urlopen(req, timeout=timeout_s) as resp:
            return resp.status, json.loads(resp.read() or b"null")
    except urllib.error.HTTPError as exc:
        raw = exc.read()
        try:
            return exc.code, json.loads(raw or b"null")
        except ValueError:
            return exc.code, raw.decode(errors="replace")


def wait_for(what: str, deadline: float, probe: Any, period_s: float = 1.0) -> Any:
    """Call ``probe()`` until it returns something truthy or ``deadline`` (monotonic) passes."""
    last: object = None
    while time.monotonic() < deadline:
        try:
            got = probe()
        except (OSError, ValueError) as exc:
            got, last = None, exc
        if got:
            return got
        time.sleep(period_s)
    say(f"gave up waiting for {what} (last error: {last})")
    return None


def vehicles_ready(api: str, sysids: tuple[int, ...]) -> list[dict[str, Any]] | None:
    """The vehicles of ``sysids`` once each is fresh and has a position, else None."""
    code, body = call(api, "GET", "/vehicles")
    if code != 200 or not isinstance(body, list):
        return None
    fresh = {v["sysid"]: v for v in body if not v.get("stale") and v.get("pos_ned_m") is not None}
    return [fresh[s] for s in sysids] if all(s in fresh for s in sysids) else None


def evaluate_truth(log_dir: str, truth: list[str]) -> dict[str, Any] | None:
    """``delaygcs evaluate --json`` of the mission's step log against the simulators' truth."""
    cmd = ["delaygcs", "evaluate", "--log", os.path.join(log_dir, "steps.jsonl"), "--json"]
    for path in truth:
        cmd += ["--truth", path]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120, check=False)
    if proc.returncode != 0:
        say(f"evaluate failed ({proc.returncode}): {proc.stdout.strip()} {proc.stderr.strip()}")
        return None
    out: dict[str, Any] = json.loads(proc.stdout)
    return out


def main(argv: list[str] | None = None) -> int:
    """Run the mission; the exit status is the verdict (see the module notes)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--api", default="http://gcs:8000", help="base URL of delaygcs serve")
    ap.add_argument("--controlled-sysid", type=int, default=1)
    ap.add_argument("--intruder-sysid", type=int, default=2)
    ap.add_argument(
        "--ready-timeout-s",
        type=float,
        default=60.0,
        help="wait this long for the API and both vehicles",
    )
    ap.add_argument("--timeout-s", type=float, default=180.0, help="wait this long for the end")
    ap.add_argument(
        "--collision-m",
        type=float,
        default=COLLISION_DISTANCE_M,
        help="separation below which the vehicles collided, m",
    )
    ap.add_argument(
        "--truth",
        action="append",
        default=[],
        metavar="FILE",
        help="simulator truth log (repeatable): judge collision on the truth too",
    )
    ap.add_argument(
        "--estimator",
        default="delayed_state",
        help="the mission's estimator: delayed_state (Algorithm 1) or delayed_output "
        "(Algorithm 2, noisy positions)",
    )
    ap.add_argument(
        "--position-noise-m",
        default="",
        metavar="R",
        help="delayed_output: the noise bound, m (empty: the API's default); the simulators' "
        "SIM_POS_NOISE of the same value is the matching pair",
    )
    ap.add_argument(
        "--solver",
        default="clarabel",
        help="the MPC's QP solver: clarabel or daqp (Clarabel solves again what DAQP does not)",
    )
    args = ap.parse_args(argv)
    api = args.api
    sysids = (args.controlled_sysid, args.intruder_sysid)

    deadline = time.monotonic() + args.ready_timeout_s

    def health_probe() -> Any:
        code, body = call(api, "GET", "/health")
        return body if code == 200 else None

    health = wait_for("GET /health", deadline, health_probe)
    if health is None:
        return 2
    say(f"API up: {json.dumps(health)}")
    ready = wait_for(f"vehicles {sysids}", deadline, lambda: vehicles_ready(api, sysids))
    if ready is None:
        return 2
    for v in ready:
        say(
            f"vehicle sysid={v['sysid']} autopilot={v.get('autopilot')} "
            f"pos_ned_m={v.get('pos_ned_m')} downlink_ms={v.get('downlink_ms')}"
        )

    request = {
        "kind": "avoidance",
        "controlled_sysid": args.controlled_sysid,
        "intruder_sysids": [args.intruder_sysid],
        "estimator": args.estimator,
        "solver": args.solver,
    }
    if args.position_noise_m.strip():
        request["position_noise_m"] = float(args.position_noise_m)
    code, body = call(api, "POST", "/missions", request)
    if code != 201:
        say(f"POST /missions -> {code}: {body}")
        return 2
    mission_id = body["id"]
    req = body["request"]
    noise = req.get("position_noise_m")
    bound = "" if noise is None else f", position noise within {noise:g} m"
    say(
        f"started mission {mission_id} ({body['status']}; estimator {req['estimator']}{bound}; "
        f"QP solver {req['solver']})"
    )

    end = time.monotonic() + args.timeout_s
    last_step = -1
    while True:
        code, body = call(api, "GET", f"/missions/{mission_id}")
        if code != 200:
            say(f"GET /missions/{mission_id} -> {code}: {body}")
            return 2
        metrics = body.get("metrics", {})
        if body["status"] not in ACTIVE:
            break
        if metrics.get("step", 0) // 50 != last_step // 50:
            last_step = metrics.get("step", 0)
            say(f"{body['status']} step={last_step} min_sep_m={metrics.get('min_separation_m')}")
        if time.monotonic() > end:
            say(f"still {body['status']} after {args.timeout_s:g} s: stopping it")
            call(api, "POST", f"/missions/{mission_id}/stop")
            return 2
        time.sleep(1.0)

    min_sep = metrics.get("min_separation_m")
    say(
        f"ended: status={body['status']} reason={body.get('reason')} steps={metrics.get('step')} "
        f"min_separation_m={min_sep} goal_reached={metrics.get('goal_reached')} "
        f"solve_ms_median={metrics.get('solve_ms_median')} "
        f"infeasible_steps={metrics.get('infeasible_steps')}"
    )
    ok = body["status"] == "completed"
    if min_sep is None or min_sep < args.collision_m:
        say(
            f"collision by the GCS's measurements (min separation {min_sep} m "
            f"< {args.collision_m} m)"
            if min_sep is not None
            else "no separation measured"
        )
        ok = False
    if args.truth:
        truth = evaluate_truth(body["log_dir"], args.truth)
        if truth is None:
            ok = False
        else:
            true_sep = truth.get("min_separation_m")
            say(
                f"truth: min_separation_m={true_sep} collision={truth.get('collision')} "
                f"containment_rate={truth.get('containment_rate')} "
                f"steps_evaluated={truth.get('steps_evaluated')}"
            )
            if truth.get("collision") or true_sep is None or true_sep < args.collision_m:
                ok = False
    say("PASS" if ok else "FAIL")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())

"""Benchmark: one GCS cycle on loopback, telemetry datagram in -> SET_POSITION_TARGET out.

What is timed (``time.perf_counter``, per cycle) is the path of :mod:`gcs.live.runner`
between the kernel handing us the controlled vehicle's LOCAL_POSITION_NED
datagram and the setpoint datagram leaving through ``sendto``:

1. decode (:class:`gcs.link.codec.MavlinkCodec`) and ingest
   (:class:`gcs.link.tracker.VehicleTracker`) of that datagram;
2. the tracker snapshots of both vehicles, their measurement steps from their
   ages (:func:`gcs.live.grid.measurement_step`);
3. :meth:`gcs.core.mission.MissionCore.step` (prediction, half-spaces, Clarabel MPC),
   the command history update;
4. the SET_POSITION_TARGET_LOCAL_NED encode and ``sendto``.

The peer is a synthetic vehicle in the same process on real UDP sockets bound to
127.0.0.1: a controlled double integrator that lands on each setpoint's position
and velocity (it "echoes" the command), and an intruder flying the thesis path
(:func:`vehicle_sim.intruder.fly_kinematic`), each sending LOCAL_POSITION_NED
(plus SYSTEM_TIME and HEARTBEAT at the start of an episode) before the cycle.
Time for the link layer is a virtual clock on the 0.1 s grid with one step of
downlink delay, so every cycle is a full avoidance step; an episode is the
thesis' avoidance run until the goal (or 300 steps), then a fresh core.

Rows: cycle p50/p99/max over ``cycles`` cycles (target p99 <= 2 ms),
and the same for its mission-step part, in wall time and in this thread's CPU
time (the machine is shared: wall-time tails include preemption).
Run with ``python -m bench.bench_gcs_cycle``.
"""

from __future__ import annotations

import socket
import time
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from bench.cli import table_main
from gcs import thesis
from gcs.core.compensation import CommandHistory, SentCommand
from gcs.core.mission import IntruderMeasurement, MissionConfig, MissionCore, OwnMeasurement
from gcs.link.codec import MavlinkCodec
from gcs.link.tracker import VehicleTracker
from gcs.live.grid import measurement_step
from vehicle_sim.intruder import IntruderBehaviour, IntruderGuidance, fly_kinematic

T0 = 1_765_700_000.0
EPISODE_STEPS = 300
LOCALHOST = "127.0.0.1"


class _Vehicles:
    """The synthetic peer: two MAVLink senders on one socket, the controlled one echoing."""

    def __init__(self, gcs_addr: tuple[str, int], dt_s: float) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((LOCALHOST, 0))
        self.sock.settimeout(2.0)
        self.gcs_addr = gcs_addr
        self.dt_s = dt_s
        self.mav = {s: mavlink2.MAVLink(None, srcSystem=s, srcComponent=1) for s in (1, 2)}
        self.parser = mavlink2.MAVLink(None)
        self.parser.robust_parsing = True
        _, pos, vel, _ = fly_kinematic(
            IntruderGuidance(
                IntruderBehaviour(), np.array(thesis.INTRUDER_START_NED_M), np.random.default_rng(0)
            ),
            np.array(thesis.INTRUDER_START_NED_M),
            (EPISODE_STEPS + 5) * dt_s,
            dt_s,
        )
        self.intr_pos, self.intr_vel = pos, vel
        self.reset()

    def reset(self) -> None:
        self.own_pos = np.array(thesis.CONTROLLED_START_NED_M, dtype=float)
        self.own_vel = np.zeros(3)
        self.i = 0

    def _send(self, sysid: int, msg: Any) -> None:
        mav = self.mav[sysid]
        self.sock.sendto(bytes(msg.pack(mav)), self.gcs_addr)
        mav.seq = (mav.seq + 1) % 256

    def hello(self, boot_ms: int, t_unix: float) -> None:
        for s in (1, 2):
            self._send(
                s,
                mavlink2.MAVLink_heartbeat_message(
                    mavlink2.MAV_TYPE_QUADROTOR, mavlink2.MAV_AUTOPILOT_PX4, 129, 6 << 16, 4, 3
                ),
            )
            self._send(s, mavlink2.MAVLink_system_time_message(int(t_unix * 1e6), boot_ms))

    def telemetry(self, boot_ms: int) -> None:
        """Intruder first, then the controlled vehicle's datagram that starts the cycle."""
        i = min(self.i, len(self.intr_pos) - 1)
        for sysid, p, v in (
            (2, self.intr_pos[i], self.intr_vel[i]),
            (1, self.own_pos, self.own_vel),
        ):
            self._send(
                sysid,
                mavlink2.MAVLink_local_position_ned_message(
                    boot_ms, *(float(x) for x in p), *(float(x) for x in v)
                ),
            )

    def follow_setpoint(self) -> None:
        data, _ = self.sock.recvfrom(65535)
        for msg in self.parser.parse_buffer(data) or []:
            if msg.get_type() == "SET_POSITION_TARGET_LOCAL_NED":
                self.own_pos = np.array([msg.x, msg.y, msg.z])
                self.own_vel = np.array([msg.vx, msg.vy, msg.vz])
        self.i += 1

    def close(self) -> None:
        self.sock.close()


def run_cycles(cycles: int = 10_000) -> dict[str, np.ndarray]:
    """Run ``cycles`` GCS cycles; per-cycle times, ms.

    ``cycle`` and its ``step`` part in wall time, ``cycle_cpu`` and ``step_cpu``
    the same in this thread's CPU time (what is left when the shared machine
    preempts us).
    """
    cfg = MissionConfig(kind="avoidance", model="double_integrator3")
    dt = cfg.dt_s
    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs.bind((LOCALHOST, 0))
    gcs.settimeout(2.0)
    veh = _Vehicles(gcs.getsockname(), dt)
    cycle_ms = np.empty(cycles)
    step_ms = np.empty(cycles)
    cycle_cpu_ms = np.empty(cycles)
    step_cpu_ms = np.empty(cycles)
    codec = MavlinkCodec()
    tracker = VehicleTracker()
    core = MissionCore(cfg)
    history = CommandHistory()
    boot_t0 = T0
    k0 = k = 50
    hist: dict[int, np.ndarray] = {}
    try:
        for c in range(cycles):
            if veh.i >= EPISODE_STEPS or c == 0:
                veh.reset()
                codec, tracker, core = MavlinkCodec(), VehicleTracker(), MissionCore(cfg)
                history, hist, k = CommandHistory(), {}, k0
                veh.hello(int((k - 1) * dt * 1e3), boot_t0 + (k - 1) * dt)
                for _ in range(4):  # heartbeats and SYSTEM_TIME, not timed
                    data, addr = gcs.recvfrom(65535)
                    tracker.ingest_all(
                        codec.decode_datagram(data, rx_time_s=boot_t0 + k * dt, peer=addr).events
                    )
            now = boot_t0 + k * dt
            veh.telemetry(int((k - 1) * dt * 1e3))  # measured one step ago
            data, addr = gcs.recvfrom(65535)  # the intruder's, not timed
            tracker.ingest_all(codec.decode_datagram(data, rx_time_s=now, peer=addr).events)
            data, addr = gcs.recvfrom(65535)
            t_in, c_in = time.perf_counter(), time.thread_time()
            tracker.ingest_all(codec.decode_datagram(data, rx_time_s=now, peer=addr).events)
            snap, isnap = tracker.snapshot(1, now), tracker.snapshot(2, now)
            assert snap.state_time_s is not None and isnap.state_time_s is not None
            own_step = measurement_step(k, now - snap.state_time_s, dt)
            istep = measurement_step(k, now - isnap.state_time_s, dt)
            assert snap.pos_ned_m is not None and snap.vel_ned_m_s is not None
            assert isnap.pos_ned_m is not None and isnap.vel_ned_m_s is not None
            own_x = np.concatenate([snap.pos_ned_m, snap.vel_ned_m_s])
            ipv = np.concatenate([isnap.pos_ned_m, isnap.vel_ned_m_s])
            hist[istep] = ipv[:3]
            t_step, c_step = time.perf_counter(), time.thread_time()
            out = core.step(
                k,
                OwnMeasurement(state=own_x, step=own_step),
                [
                    IntruderMeasurement(
                        sysid=2,
                        state=ipv,
                        step=istep,
                        history_pos_ned_m=np.array([hist[s] for s in sorted(hist)]),
                    )
                ],
                history,
                1,
            )
            history = history.append(SentCommand(send_step=k, u=out.u)).prune(own_step, 1)
            step_ms[c] = 1e3 * (time.perf_counter() - t_step)
            step_cpu_ms[c] = 1e3 * (time.thread_time() - c_step)
            sp = out.setpoint
            p, v, a = (
                tuple(float(x) for x in g) for g in (sp.pos_ned_m, sp.vel_ned_m_s, sp.acc_ned_m_s2)
            )
            gcs.sendto(
                codec.set_position_target_local_ned(
                    1, time_boot_ms=int(k * dt * 1e3), pos_ned_m=p, vel_ned_m_s=v, acc_ned_m_s2=a
                ),
                addr,
            )
            cycle_ms[c] = 1e3 * (time.perf_counter() - t_in)
            cycle_cpu_ms[c] = 1e3 * (time.thread_time() - c_in)
            tracker.setpoint_sent(1, send_time_s=now, pos_ned_m=p, vel_ned_m_s=v, acc_ned_m_s2=a)
            veh.follow_setpoint()
            if out.goal_reached:
                veh.i = EPISODE_STEPS
            k += 1
    finally:
        veh.close()
        gcs.close()
    return {"cycle": cycle_ms, "step": step_ms, "cycle_cpu": cycle_cpu_ms, "step_cpu": step_cpu_ms}


def rows_gcs_cycle(cycles: int = 10_000) -> list[dict[str, Any]]:
    """One row per timed part: cycles, p50/p99/max in ms, and whether p99 meets 2 ms."""
    times = run_cycles(cycles)
    rows: list[dict[str, Any]] = []
    for part, label in (
        ("cycle", "datagram in -> setpoint out (wall)"),
        ("step", "mission.step part (wall)"),
        ("cycle_cpu", "datagram in -> setpoint out (CPU)"),
        ("step_cpu", "mission.step part (CPU)"),
    ):
        t = times[part]
        p99 = float(np.percentile(t, 99))
        rows.append(
            {
                "part": label,
                "cycles": len(t),
                "p50_ms": round(float(np.median(t)), 3),
                "p99_ms": round(p99, 3),
                "max_ms": round(float(np.max(t)), 3),
                "target_p99_ms": 2.0,
                "meets_target": p99 <= 2.0,
            }
        )
    return rows


main = table_main(rows_gcs_cycle, "GCS cycle on 127.0.0.1 (ms)")
"""Print the table."""


if __name__ == "__main__":
    raise SystemExit(main())

# delaygcs SITL stack: two simulated quadrotors, the GCS/API, a one-shot avoidance mission
# and (profile "proxy") a latency proxy between the GCS and the controlled vehicle.
#
#   docker compose -f docker/docker-compose.yml up --build                   (viewer on :8000)
#   docker compose -f docker/docker-compose.yml up --build --exit-code-from mission   (SITL test)
#
# Published on the host (127.0.0.1 only):
#   http://127.0.0.1:${GCS_API_PORT:-8000}/        live viewer; /docs OpenAPI; /health
#   udp 127.0.0.1:${GCS_MAVLINK_PORT:-14550}        the GCS's MAVLink port (QGroundControl or
#                                                   MAVProxy: --master udpout:127.0.0.1:14550)
#   udp 127.0.0.1:18570 / 18571                     the controlled / intruder simulator directly
#
# Variables (defaults in brackets; the thesis' delays are 1..4 steps of 0.1 s):
#   BASE [python:3.11-slim]       base image of docker/Dockerfile
#   DELAYGCS_IMAGE [delaygcs:local]  tag of the built image
#   SIM_UPLINK_MS [100]           GCS->vehicle delay injected by the simulators, ms
#   SIM_DOWNLINK_MS [200]         vehicle->GCS delay, ms
#   SIM_JITTER_MS [0]             extra uniform delay U[0, J] per datagram, ms
#   SIM_LOSS_UP / SIM_LOSS_DOWN [0]  loss per direction, percent
#   SIM_SPEEDUP [1]               simulation speed-up
#   SIM_INTR_KIND [0]             intruder path: 0 thesis waypoints, 1 line, 2 circle, 3 random
#   SIM_POS_NOISE [0]             position noise of both simulators' telemetry, uniform in a
#                                 ball of this radius, m
#   MISSION_ESTIMATOR [delayed_state]  the mission's estimator: delayed_state (Algorithm 1) or
#                                 delayed_output (Algorithm 2, for noisy positions)
#   MISSION_POSITION_NOISE_M []   delayed_output's noise bound, m (empty: the API's 0.05);
#                                 the matching pair of SIM_POS_NOISE
#   MISSION_SOLVER [clarabel]     the MPC's QP solver: clarabel or daqp (Clarabel solves again
#                                 whatever DAQP does not)
#   CONTROLLED_GCS [gcs:14550]    where the controlled vehicle sends telemetry
#                                 (proxy:14560 together with --profile proxy)
#   PROXY_UPLINK_MS / PROXY_DOWNLINK_MS / PROXY_JITTER_MS [100 / 200 / 0]  proxy delays, ms
#   MISSION_TIMEOUT_S [180]       give-up time of the mission client
#   DELAYGCS_API_TOKEN [unset]    bearer token of mutating API routes (GCS and mission client)
#   GCS_API_PORT [8000], GCS_MAVLINK_PORT [14550]  host ports

# Dependencies are one level deep on purpose (podman 4.3 may fail to start a chain of
# --requires); the simulators need no order: they keep sending to gcs:14550 until it answers.
x-delaygcs: &delaygcs
  image: ${DELAYGCS_IMAGE:-delaygcs:local}
  build:
    context: ..
    dockerfile: docker/Dockerfile
    args:
      BASE: ${BASE:-python:3.11-slim}
  init: true
  networks: [sitl]

services:
  gcs:
    <<: *delaygcs
    # --forward-learn: a QGroundControl/MAVProxy on the host (the MAVLink port is published
    # on the host's loopback only) that sends its heartbeat sees the vehicles through it.
    # --host 0.0.0.0 inside the container, published on the host's loopback only: without
    # a DELAYGCS_API_TOKEN that needs --insecure-no-token; --allowed-host gcs: the mission
    # client reaches the API as http://gcs:8000
    command: [serve, --listen, "udpin:0.0.0.0:14550", --host, 0.0.0.0, --port, "8000",
              --data-dir, /data, --forward-learn, --insecure-no-token, --allowed-host, gcs]
    environment:
      - DELAYGCS_API_TOKEN
    ports:
      - "127.0.0.1:${GCS_API_PORT:-8000}:8000"
      - "127.0.0.1:${GCS_MAVLINK_PORT:-14550}:14550/udp"
    volumes:
      - gcs-data:/data
    healthcheck:
      # with a token, reads need it too
      test: [CMD, python, -c,
             "import os, urllib.request as u; t = os.environ.get('DELAYGCS_API_TOKEN'); u.urlopen(u.Request('http://127.0.0.1:8000/health', headers={'Authorization': 'Bearer ' + t} if t else {}), timeout=3)"]
      interval: 2s
      timeout: 3s
      retries: 30
      start_period: 5s

  controlled:
    <<: *delaygcs
    command: [sim, --sysid, "1", --role, controlled, --bind, 0.0.0.0, --port, "18570",
              --gcs, "${CONTROLLED_GCS:-gcs:14550}",
              --uplink-ms, "${SIM_UPLINK_MS:-100}", --downlink-ms, "${SIM_DOWNLINK_MS:-200}",
              --jitter-ms, "${SIM_JITTER_MS:-0}",
              --loss-up, "${SIM_LOSS_UP:-0}", --loss-down, "${SIM_LOSS_DOWN:-0}",
              --speedup, "${SIM_SPEEDUP:-1}", --seed, "1",
              --param, "SIM_POS_NOISE=${SIM_POS_NOISE:-0}",
              --truth, /logs/controlled-truth.jsonl]
    ports:
      - "127.0.0.1:18570:18570/udp"
    volumes:
      - sim-logs:/logs
    healthcheck:
      # the simulator's UDP port is bound (python only: no curl or netstat in the image)
      test: [CMD, python, -c,
             "import sys; p = ':%04X ' % 18570; sys.exit(all(p not in l for l in open('/proc/net/udp')))"]
      interval: 2s
      timeout: 3s
      retries: 30
      start_period: 3s

  intruder:
    <<: *delaygcs
    command: [sim, --sysid, "2", --role, intruder, --bind, 0.0.0.0, --port, "18571",
              --gcs, "gcs:14550",
              --uplink-ms, "${SIM_UPLINK_MS:-100}", --downlink-ms, "${SIM_DOWNLINK_MS:-200}",
              --jitter-ms, "${SIM_JITTER_MS:-0}",
              --loss-up, "${SIM_LOSS_UP:-0}", --loss-down, "${SIM_LOSS_DOWN:-0}",
              --speedup, "${SIM_SPEEDUP:-1}", --seed, "2",
              --param, "SIM_INTR_KIND=${SIM_INTR_KIND:-0}",
              --param, "SIM_POS_NOISE=${SIM_POS_NOISE:-0}",
              --truth, /logs/intruder-truth.jsonl]
    ports:
      - "127.0.0.1:18571:18571/udp"
    volumes:
      - sim-logs:/logs
    healthcheck:
      test: [CMD, python, -c,
             "import sys; p = ':%04X ' % 18571; sys.exit(all(p not in l for l in open('/proc/net/udp')))"]
      interval: 2s
      timeout: 3s
      retries: 30
      start_period: 3s

  proxy:
    <<: *delaygcs
    profiles: [proxy]
    command: [proxy, --listen, "0.0.0.0:14560", --gcs, "gcs:14550", --gcs-bind, "0.0.0.0:0",
              --uplink-ms, "${PROXY_UPLINK_MS:-100}", --downlink-ms, "${PROXY_DOWNLINK_MS:-200}",
              --jitter-ms, "${PROXY_JITTER_MS:-0}"]
    depends_on:
      gcs:
        condition: service_healthy
    healthcheck:
      test: [CMD, python, -c,
             "import sys; p = ':%04X ' % 14560; sys.exit(all(p not in l for l in open('/proc/net/udp')))"]
      interval: 2s
      timeout: 3s
      retries: 30
      start_period: 3s

  mission:
    <<: *delaygcs
    entrypoint: [python, /opt/delaygcs/share/mission_client.py]
    command: [--api, "http://gcs:8000", --controlled-sysid, "1", --intruder-sysid, "2",
              --timeout-s, "${MISSION_TIMEOUT_S:-180}",
              --estimator, "${MISSION_ESTIMATOR:-delayed_state}",
              --position-noise-m, "${MISSION_POSITION_NOISE_M:-}",
              --solver, "${MISSION_SOLVER:-clarabel}",
              --truth, /logs/controlled-truth.jsonl, --truth, /logs/intruder-truth.jsonl]
    environment:
      - DELAYGCS_API_TOKEN
    volumes:
      - gcs-data:/data:ro
      - sim-logs:/logs:ro
    restart: "no"
    depends_on:
      gcs:
        condition: service_healthy
      controlled:
        condition: service_healthy
      intruder:
        condition: service_healthy
    healthcheck:
      disable: true

networks:
  sitl: {}

volumes:
  gcs-data: {}
  sim-logs: {}

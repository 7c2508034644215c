#!/usr/bin/env bash
# compose-test: the whole docker/ SITL stack under a real container engine, end to end.
#
#   bash docker/compose-test.sh            (what `make compose-test` runs)
#   bash docker/compose-test.sh --prepare  (engine and base image only)
#
# 1. engine: a working `docker` + docker-compose, else podman + podman-compose; installs the
#    podman stack from Debian (apt) when none is there; podman-compose is the lock's, from
#    .venv (the `compose` extra) or a private venv. Podman runs with its own containers.conf/
#    storage.conf under $WORK (runc, cgroupfs, rlimits within the host's hard limits); nothing
#    in /etc is changed.
# 2. base image without a registry: mmdebstrap of Debian (python3, venv, pip, CA certificates,
#    plus the host's extra CAs so pip inside the build can reach the index), from the mirror in
#    apt's own sources read at run time; built once, reused while the image exists.
# 3. builds the project image with BASE set to that image, runs the stack with
#    `--exit-code-from mission`, and meanwhile checks from the host that GET /health answers,
#    that the services' healthchecks pass, and that a pymavlink client receives heartbeats of
#    both simulated vehicles through the published UDP port.
# 4. passes only if the mission service exits 0 (mission completed, no collision on the GCS's
#    measurements nor on the simulators' truth) and every host check passed; a trap tears down
#    the stack's containers, networks and volumes. Logs stay in $WORK/logs.
#
# Environment: DELAYGCS_ENGINE=auto|podman|docker (docker: any working engine, e.g. DOCKER_HOST
# pointing at a dockerd), DELAYGCS_COMPOSE_WORK (work folder, default ~/.cache/delaygcs-compose),
# DELAYGCS_COMPOSE_TIMEOUT_S (whole-run limit, default 600), PY (host python with pymavlink,
# default .venv/bin/python), HOST_MAVLINK (endpoints the host client joins, default
# 127.0.0.1:14550), and every variable docker/docker-compose.yml documents (SIM_UPLINK_MS, ...).
set -euo pipefail

ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
COMPOSE_FILE="$ROOT/docker/docker-compose.yml"
WORK=${DELAYGCS_COMPOSE_WORK:-${XDG_CACHE_HOME:-$HOME/.cache}/delaygcs-compose}
ENGINE=${DELAYGCS_ENGINE:-auto}
TIMEOUT_S=${DELAYGCS_COMPOSE_TIMEOUT_S:-600}
PROJECT=${COMPOSE_PROJECT_NAME:-delaygcs-test}
BASE_IMAGE=localhost/delaygcs-base:bookworm
PY=${PY:-$ROOT/.venv/bin/python}
API_URL=http://127.0.0.1:${GCS_API_PORT:-8000}
MAVLINK_PORT=${GCS_MAVLINK_PORT:-14550}
T0=$(date +%s)

say() { printf 'compose-test [%3ds]: %s\n' "$(( $(date +%s) - T0 ))" "$*" >&2; }
die() { say "FAIL: $*"; exit 1; }

mkdir -p "$WORK"

# ---------------------------------------------------------------- engine
docker_works() {
    command -v docker >/dev/null 2>&1 && docker info >/dev/null 2>&1 || return 1
    if docker compose version >/dev/null 2>&1; then COMPOSE=(docker compose)
    elif command -v docker-compose >/dev/null 2>&1; then COMPOSE=(docker-compose)
    else return 1; fi
}

setup_podman() {
    if ! command -v podman >/dev/null 2>&1 || ! command -v runc >/dev/null 2>&1 \
        || ! command -v iptables >/dev/null 2>&1; then
        command -v apt-get >/dev/null 2>&1 || die "no container engine and no apt-get to install one"
        say "installing podman from Debian"
        DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends \
            podman runc uidmap slirp4netns netavark aardvark-dns catatonit iptables >/dev/null
    fi
    # podman-compose at the lock's version: `make compose-test` installs the `compose` extra into
    # .venv; run by hand without it, a private venv gets it from the same lock
    local venv="$ROOT/.venv"
    if [ ! -x "$venv/bin/podman-compose" ]; then
        venv="$WORK/podman-compose-venv"
        say "installing podman-compose from PyPI into $venv"
        python3 -m venv "$venv"
        "$venv/bin/pip" install -q --disable-pip-version-check \
            -c "$ROOT/requirements-lock.txt" podman-compose
    fi
    # crun 1.8 refuses this kind of hybrid cgroup v1+v2 host, so runc; rlimits must stay within
    # the host's hard limits because root here may lack CAP_SYS_RESOURCE.
    local nofile nproc
    nofile=$(ulimit -Hn); nproc=$(ulimit -Hu)
    [ "$nofile" = unlimited ] && nofile=1048576
    [ "$nproc" = unlimited ] && nproc=1048576
    nofile=$(( nofile < 16384 ? nofile : 16384 )); nproc=$(( nproc < 16384 ? nproc : 16384 ))
    mkdir -p "$WORK/podman/storage" "$WORK/podman/run"
    cat >"$WORK/podman/containers.conf" <<EOF
[containers]
default_ulimits = ["nofile=$nofile:$nofile", "nproc=$nproc:$nproc"]
[engine]
runtime = "runc"
cgroup_manager = "cgroupfs"
events_logger = "file"
[network]
network_backend = "netavark"
EOF
    cat >"$WORK/podman/storage.conf" <<EOF
[storage]
driver = "overlay"
graphroot = "$WORK/podman/storage"
runroot = "$WORK/podman/run"
EOF
    export CONTAINERS_CONF="$WORK/podman/containers.conf"
    export CONTAINERS_STORAGE_CONF="$WORK/podman/storage.conf"
    export BUILDAH_FORMAT=docker   # keep HEALTHCHECK in the image (OCI format drops it)
    COMPOSE=("$venv/bin/podman-compose")
}

case "$ENGINE" in
    docker) docker_works || die "DELAYGCS_ENGINE=docker but no working docker + compose";
            CLI=docker ;;
    podman) setup_podman; CLI=podman ;;
    auto) if docker_works; then CLI=docker; else setup_podman; CLI=podman; fi ;;
    *) die "DELAYGCS_ENGINE must be auto, podman or docker" ;;
esac
say "engine: $CLI, compose: ${COMPOSE[*]}"

image_exists() {
    if [ "$CLI" = podman ]; then podman image exists "$1"
    else docker image inspect "$1" >/dev/null 2>&1; fi
}

# ---------------------------------------------------------------- base image
apt_mirror() {
    # the first URIs: line of apt's deb822 sources, else the first `deb` line
    local f uri=""
    for f in /etc/apt/sources.list.d/debian.sources /etc/apt/sources.list.d/*.sources; do
        [ -r "$f" ] || continue
        uri=$(awk '/^URIs:/ {print $2; exit}' "$f")
        [ -n "$uri" ] && break
    done
    if [ -z "$uri" ] && [ -r /etc/apt/sources.list ]; then
        uri=$(awk '$1 == "deb" {for (i = 2; i <= NF; i++) if ($i ~ /:\/\//) {print $i; exit}}' \
            /etc/apt/sources.list)
    fi
    [ -n "$uri" ] || die "cannot read a Debian mirror from apt's sources"
    printf '%s\n' "$uri"
}

build_base() {
    command -v mmdebstrap >/dev/null 2>&1 || {
        say "installing mmdebstrap from Debian"
        DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends \
            mmdebstrap >/dev/null
    }
    local mirror suite hooks=()
    mirror=$(apt_mirror)
    suite=bookworm   # Python 3.11 as in python:3.11-slim
    # the host's extra CAs (e.g. a proxy's), so pip inside builds trusts what the host trusts
    if compgen -G '/usr/local/share/ca-certificates/*.crt' >/dev/null; then
        hooks+=(--customize-hook='mkdir -p "$1/usr/local/share/ca-certificates"')
        local crt
        for crt in /usr/local/share/ca-certificates/*.crt; do
            hooks+=(--customize-hook="copy-in $crt /usr/local/share/ca-certificates")
        done
    fi
    hooks+=(--customize-hook='chroot "$1" update-ca-certificates >/dev/null')
    # a Dockerfile written for python:3.11-slim expects pip to install without complaint
    hooks+=(--customize-hook='rm -f "$1"/usr/lib/python3*/EXTERNALLY-MANAGED')
    hooks+=(--customize-hook='rm -rf "$1"/var/lib/apt/lists/* "$1"/var/cache/apt/*')
    say "building base image $BASE_IMAGE with mmdebstrap ($suite)"
    mmdebstrap --quiet --variant=minbase \
        --include=python3,python3-venv,python3-pip,python-is-python3,ca-certificates \
        "${hooks[@]}" "$suite" - "$mirror" \
        | "$CLI" import --change 'CMD ["python3"]' - "$BASE_IMAGE" >/dev/null
}

if image_exists "$BASE_IMAGE"; then say "base image $BASE_IMAGE present"; else build_base; fi
export BASE=$BASE_IMAGE
if [ "${1:-}" = --prepare ]; then say "engine and base image ready"; exit 0; fi

# ---------------------------------------------------------------- stack
compose() { "${COMPOSE[@]}" -p "$PROJECT" -f "$COMPOSE_FILE" "$@"; }

LOG_DIR="$WORK/logs"   # kept after the run: build, up, host checks, down
rm -rf "$LOG_DIR"; mkdir -p "$LOG_DIR"
UP_PID=""
HB_PID=""
teardown() {
    local rc=$?
    trap - EXIT INT TERM
    for pid in "$HB_PID" "$UP_PID"; do
        if [ -n "$pid" ] && kill -0 "$pid" 2>/dev/null; then kill "$pid" 2>/dev/null || true; fi
    done
    say "tearing down (containers, networks, volumes)"
    compose --profile proxy down -v --remove-orphans -t 5 >"$LOG_DIR/down.log" 2>&1 \
        || { say "down failed:"; cat "$LOG_DIR/down.log" >&2; }
    say "total $(( $(date +%s) - T0 )) s, exit $rc (logs in $LOG_DIR)"
    exit "$rc"
}
trap teardown EXIT
trap 'exit 130' INT TERM

say "building the project image (BASE=$BASE)"
# one image serves every service: build it once (through the service that publishes the API)
compose build gcs >"$LOG_DIR/build.log" 2>&1 \
    || { tail -n 40 "$LOG_DIR/build.log" >&2; die "build failed"; }

say "checking the image's packages against the lock"
# every distribution in the image (but delaygcs itself) at exactly the lock's version
"$CLI" run --rm -i --network none --entrypoint python "${DELAYGCS_IMAGE:-delaygcs:local}" - \
    >"$LOG_DIR/image-packages.txt" <<'EOF'
import importlib.metadata as md
for dist in md.distributions():
    print(f"{dist.metadata['Name']}=={dist.version}")
EOF
"$PY" - "$ROOT/requirements-lock.txt" "$LOG_DIR/image-packages.txt" <<'EOF' \
    || die "the image's packages differ from the lock"
import re
import sys

def pins(path):
    out = {}
    for line in open(path):
        line = line.split("#")[0].strip()
        if "==" in line:
            name, version = line.split("==", 1)
            out[re.sub(r"[-_.]+", "-", name).lower()] = version.strip()
    return out

lock, image = pins(sys.argv[1]), pins(sys.argv[2])
image.pop("delaygcs", None)
bad = {n: (v, lock.get(n)) for n, v in image.items() if lock.get(n) != v}
print(f"{len(image)} packages in the image, {len(bad)} not at the lock's version: {bad}")
sys.exit(1 if bad else 0)
EOF

say "starting the stack: up --exit-code-from mission"
UP_ARGS=(--abort-on-container-exit --exit-code-from mission)
# podman-compose starts every container at once and hands depends_on to podman as --requires;
# podman 4.3 then races starting a dependency twice and stops it. It cannot wait on healthchecks
# before podman 4.6 either, so --no-deps loses nothing: the mission client waits for the API
# and both vehicles itself. Docker keeps depends_on with condition: service_healthy.
[ "$CLI" = podman ] && UP_ARGS+=(--no-deps)
compose up "${UP_ARGS[@]}" >"$LOG_DIR/up.log" 2>&1 &
UP_PID=$!

# host check 1: GET /health through the published API port
health_ok=0
deadline=$(( $(date +%s) + 120 ))
while [ "$(date +%s)" -lt "$deadline" ] && kill -0 "$UP_PID" 2>/dev/null; do
    if "$PY" - "$API_URL/health" >"$LOG_DIR/health.json" 2>/dev/null <<'PYEOF'
import sys, urllib.request
with urllib.request.urlopen(sys.argv[1], timeout=3) as r:
    sys.stdout.write(r.read().decode())
    sys.exit(0 if r.status == 200 else 1)
PYEOF
    then health_ok=1; break; fi
    sleep 1
done
if [ "$health_ok" = 1 ]; then say "host: GET /health -> $(head -c 300 "$LOG_DIR/health.json")"
else say "host: GET $API_URL/health did not answer"; fi

# host check 2, alongside the rest: heartbeats of both simulated vehicles through the published
# MAVLink UDP port (HOST_MAVLINK: comma-separated 127.0.0.1:PORT endpoints to join). It starts
# once the API answers and reopens a silent socket: a UDP flow sent before the port was
# published stays in conntrack without the port's DNAT for as long as it keeps sending.
HOST_MAVLINK=${HOST_MAVLINK:-127.0.0.1:$MAVLINK_PORT}
"$PY" - "$HOST_MAVLINK" >"$LOG_DIR/heartbeats.log" 2>&1 <<'PYEOF' &
"""Join like QGroundControl/MAVProxy on the host: send our heartbeat, collect the vehicles'."""
import os, signal, sys, time
os.environ.setdefault("MAVLINK20", "1")
signal.signal(signal.SIGTERM, lambda *_: sys.exit(1))  # report what was seen when stopped
from pymavlink import mavutil

ends = [e.strip() for e in sys.argv[1].split(",") if e.strip()]
if any(not e.startswith("127.0.0.1:") for e in ends):
    sys.exit("only 127.0.0.1 endpoints")


def connect(end: str) -> mavutil.mavudp:
    return mavutil.mavlink_connection(
        f"udpout:{end}", source_system=250,
        source_component=mavutil.mavlink.MAV_COMP_ID_MISSIONPLANNER)


conns = [connect(e) for e in ends]
heard = [time.monotonic()] * len(ends)
seen: dict[int, int] = {}
deadline = time.monotonic() + 40.0
next_hb = 0.0
try:
    while time.monotonic() < deadline and not {1, 2} <= set(seen):
        if time.monotonic() >= next_hb:
            for c in conns:
                c.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS,
                                     mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            next_hb = time.monotonic() + 1.0
        got = False
        for i, c in enumerate(conns):
            msg = c.recv_match(blocking=False)
            if msg is None:
                if time.monotonic() - heard[i] > 5.0:  # silent: new socket, new flow
                    c.close()
                    conns[i], heard[i] = connect(ends[i]), time.monotonic()
                continue
            got = True
            heard[i] = time.monotonic()
            if msg.get_type() == "HEARTBEAT" and msg.type == mavutil.mavlink.MAV_TYPE_QUADROTOR:
                seen[msg.get_srcSystem()] = seen.get(msg.get_srcSystem(), 0) + 1
        if not got:
            time.sleep(0.02)
finally:
    print(f"{','.join(ends)}: quadrotor heartbeats by sysid {dict(sorted(seen.items()))}",
          flush=True)
sys.exit(0 if {1, 2} <= set(seen) else 1)
PYEOF
HB_PID=$!


# the services' own healthchecks (podman without systemd has no health timers, so
# podman-compose cannot wait on them: run them here; docker evaluates them itself)
health_cmds_ok=1
for svc in gcs controlled intruder; do
    state=missing
    for _ in $(seq 20); do
        kill -0 "$UP_PID" 2>/dev/null || break
        ctr=$("$CLI" ps -q --filter "label=com.docker.compose.project=$PROJECT" \
            --filter "label=com.docker.compose.service=$svc" | head -n 1)
        if [ -n "$ctr" ]; then
            if [ "$CLI" = podman ]; then
                if podman healthcheck run "$ctr" >/dev/null 2>&1; then state=healthy
                else state=unhealthy; fi
            else
                state=$(docker inspect -f '{{.State.Health.Status}}' "$ctr" 2>/dev/null || echo none)
            fi
        fi
        [ "$state" = healthy ] && break
        sleep 1
    done
    say "healthcheck of $svc: $state"
    [ "$state" = healthy ] || health_cmds_ok=0
done

# the mission decides the stack's exit code
up_rc=0
wait_deadline=$(( T0 + TIMEOUT_S ))
while kill -0 "$UP_PID" 2>/dev/null; do
    [ "$(date +%s)" -lt "$wait_deadline" ] || { say "stack still running after ${TIMEOUT_S}s"; break; }
    sleep 1
done
if kill -0 "$UP_PID" 2>/dev/null; then up_rc=124; else wait "$UP_PID" || up_rc=$?; fi
UP_PID=""
hb_ok=0
if [ -n "$HB_PID" ]; then
    if kill -0 "$HB_PID" 2>/dev/null; then kill "$HB_PID" 2>/dev/null || true; fi
    if wait "$HB_PID" 2>/dev/null; then hb_ok=1; fi
fi
HB_PID=""
say "host: MAVLink $(tail -n 1 "$LOG_DIR/heartbeats.log" 2>/dev/null)"
grep -a 'mission: ' "$LOG_DIR/up.log" | sed 's/^.*mission: /  mission: /' >&2 || true
if [ "$up_rc" != 0 ]; then
    say "stack log (last 40 lines):"; grep -av 'systemd connection' "$LOG_DIR/up.log" | tail -n 40 >&2
fi

fails=()
[ "$health_ok" = 1 ] || fails+=("GET /health from the host")
[ "$hb_ok" = 1 ] || fails+=("host heartbeats of sysid 1 and 2 via $HOST_MAVLINK")
[ "$health_cmds_ok" = 1 ] || fails+=("service healthchecks")
[ "$up_rc" = 0 ] || fails+=("mission service exit code $up_rc")
if [ "${#fails[@]}" -gt 0 ]; then die "$(IFS=';'; echo "${fails[*]}")"; fi
say "PASS: mission completed without collision; /health, healthchecks, both vehicles' heartbeats"

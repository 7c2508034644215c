"""Offline checks of docker/docker-compose.yml with Debian's ``docker-compose config -q``.

``docker-compose`` 1.29 (Debian) validates a file without an engine: unknown keys, wrong types
and dangling ``depends_on`` fail, so a deliberately broken copy must fail (the check can fail).
podman-compose's ``config`` returns 0 even for invalid files and is not used here. The resolved
file is then checked for what issue 7 asks of the stack. Without docker-compose (and no apt to
install it) the tests skip with the reason.
"""

from __future__ import annotations

import os
import shutil
import subprocess
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

REPO_ROOT = Path(__file__).resolve().parents[2]
COMPOSE_FILE = REPO_ROOT / "docker" / "docker-compose.yml"
DOCKERFILE = REPO_ROOT / "docker" / "Dockerfile"
SERVICES = {"gcs", "controlled", "intruder", "proxy", "mission"}


def _install_docker_compose() -> str | None:
    """Debian's docker-compose, installed with apt when missing; None if that is impossible.

    ``config`` output (short port strings, ``-q``) is that of docker-compose 1.29.
    """
    found = shutil.which("docker-compose")
    if found or os.geteuid() != 0 or shutil.which("apt-get") is None:
        return found
    proc = subprocess.run(
        ["apt-get", "install", "-y", "-q", "--no-install-recommends", "docker-compose"],
        env={**os.environ, "DEBIAN_FRONTEND": "noninteractive"},
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )
    return shutil.which("docker-compose") if proc.returncode == 0 else None


@pytest.fixture(scope="module")
def docker_compose() -> str:
    """Path of Debian's docker-compose (skip when it cannot be had)."""
    path = _install_docker_compose()
    if path is None:
        pytest.skip("Debian's docker-compose is not installed and cannot be installed here")
    return path


def _clean_env(**extra: str) -> dict[str, str]:
    """The environment without the stack's variables, so the file's own defaults show."""
    drop = (
        "BASE",
        "DELAYGCS_",
        "SIM_",
        "PROXY_",
        "GCS_",
        "MISSION_",
        "CONTROLLED_",
        "COMPOSE_",
        "DOCKER_",
    )
    env = {k: v for k, v in os.environ.items() if not k.startswith(drop)}
    env.update(extra)
    return env


def _config(
    docker_compose: str, path: Path, *args: str, env: dict[str, str] | None = None
) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [docker_compose, "-f", str(path), *args, "config", *(("-q",) if not args else ())],
        cwd=path.parent,
        env=env or _clean_env(),
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )


def _resolved(docker_compose: str, **env: str) -> dict[str, Any]:
    yaml = pytest.importorskip("yaml")
    proc = subprocess.run(
        [docker_compose, "-f", str(COMPOSE_FILE), "--profile", "proxy", "config"],
        cwd=COMPOSE_FILE.parent,
        env=_clean_env(**env),
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    )
    out: dict[str, Any] = yaml.safe_load(proc.stdout)
    return out


def test_compose_file_is_valid(docker_compose: str) -> None:
    proc = _config(docker_compose, COMPOSE_FILE)
    assert proc.returncode == 0, proc.stderr


def _replace(old: str, new: str) -> Callable[[str], str]:
    def edit(text: str) -> str:
        assert old in text, f"{old!r} not in the compose file: update this test"
        return text.replace(old, new, 1)

    return edit


BROKEN: list[tuple[str, Callable[[str], str], str]] = [
    (
        "unknown key in a service",
        _replace("  gcs:\n    <<: *delaygcs\n", "  gcs:\n    <<: *delaygcs\n    inti: 1\n"),
        "inti",
    ),
    ("unknown top-level key", lambda t: t + "\nservicez: {}\n", "servicez"),
    (
        "dangling depends_on",
        _replace(
            "      controlled:\n        condition: service_healthy",
            "      nosuchservice:\n        condition: service_healthy",
        ),
        "nosuchservice",
    ),
    (
        "wrong type of ports",
        _replace(
            '    ports:\n      - "127.0.0.1:${GCS_API_PORT:-8000}:8000"',
            "    ports: 8000\n    x-old:\n      -",
        ),
        "ports",
    ),
    ("wrong type of init", _replace("  init: true\n", "  init: [yes]\n"), "init"),
    (
        "undeclared named volume",
        _replace("      - gcs-data:/data\n", "      - gcs-dta:/data\n"),
        "gcs-dta",
    ),
]


@pytest.mark.parametrize(("name", "edit", "word"), BROKEN, ids=[b[0] for b in BROKEN])
def test_broken_copy_fails(
    docker_compose: str, tmp_path: Path, name: str, edit: Callable[[str], str], word: str
) -> None:
    (tmp_path / "docker").mkdir()
    broken = tmp_path / "docker" / "docker-compose.yml"
    broken.write_text(edit(COMPOSE_FILE.read_text()))
    good = tmp_path / "docker" / "good.yml"
    good.write_text(COMPOSE_FILE.read_text())
    assert _config(docker_compose, good).returncode == 0, "the unbroken copy must pass"
    proc = _config(docker_compose, broken)
    assert proc.returncode != 0, f"{name}: docker-compose config accepted a broken file"
    assert word in proc.stderr + proc.stdout, proc.stderr


def test_stack_shape(docker_compose: str) -> None:
    cfg = _resolved(docker_compose)
    services = cfg["services"]
    assert set(services) == SERVICES
    for name, svc in services.items():
        assert svc["init"] is True, name
        assert svc["image"] == "delaygcs:local", name
        assert svc["build"]["args"]["BASE"] == "python:3.11-slim", name
        assert Path(svc["build"]["dockerfile"]).name == "Dockerfile", name
    assert services["proxy"]["profiles"] == ["proxy"]
    for name in ("gcs", "controlled", "intruder", "proxy"):
        test = services[name]["healthcheck"]["test"]
        assert test[:2] == ["CMD", "python"], (name, test)
    # the API and MAVLink are published on the host's loopback only
    assert set(services["gcs"]["ports"]) == {"127.0.0.1:8000:8000/tcp", "127.0.0.1:14550:14550/udp"}
    for name in ("controlled", "intruder"):
        assert all(p.startswith("127.0.0.1:") for p in services[name]["ports"]), name
    deps = services["mission"]["depends_on"]
    assert set(deps) == {"gcs", "controlled", "intruder"}
    assert all(d["condition"] == "service_healthy" for d in deps.values())
    assert set(cfg["volumes"]) == {"gcs-data", "sim-logs"}
    assert "gcs-data:/data:rw" in services["gcs"]["volumes"]


@pytest.mark.parametrize(
    ("env", "service", "expected"),
    [
        ({}, "controlled", ["--uplink-ms", "100", "--downlink-ms", "200", "--jitter-ms", "0"]),
        (
            {"SIM_UPLINK_MS": "300", "SIM_JITTER_MS": "20"},
            "intruder",
            ["--uplink-ms", "300", "--downlink-ms", "200", "--jitter-ms", "20"],
        ),
        ({}, "controlled", ["--gcs", "gcs:14550"]),
        ({"CONTROLLED_GCS": "proxy:14560"}, "controlled", ["--gcs", "proxy:14560"]),
        ({}, "intruder", ["--sysid", "2", "--role", "intruder"]),
        ({}, "intruder", ["--param", "SIM_INTR_KIND=0"]),
        ({"PROXY_DOWNLINK_MS": "400"}, "proxy", ["--downlink-ms", "400"]),
        ({}, "gcs", ["--listen", "udpin:0.0.0.0:14550", "--host", "0.0.0.0"]),
    ],
)
def test_variables_and_defaults(
    docker_compose: str, env: dict[str, str], service: str, expected: list[str]
) -> None:
    command = _resolved(docker_compose, **env)["services"][service]["command"]
    n = len(expected)
    assert any(command[i : i + n] == expected for i in range(len(command))), command


def test_base_build_arg_is_overridable(docker_compose: str) -> None:
    cfg = _resolved(docker_compose, BASE="localhost/delaygcs-base:bookworm", GCS_API_PORT="18000")
    assert cfg["services"]["gcs"]["build"]["args"]["BASE"] == "localhost/delaygcs-base:bookworm"
    assert "127.0.0.1:18000:8000/tcp" in cfg["services"]["gcs"]["ports"]


def test_dockerfile_shape() -> None:
    text = DOCKERFILE.read_text()
    lines = [ln.strip() for ln in text.splitlines() if ln.strip() and not ln.startswith("#")]
    assert lines[0] == "ARG BASE=python:3.11-slim"
    froms = [ln for ln in lines if ln.startswith("FROM ")]
    assert froms and all(ln.split()[1] == "${BASE}" for ln in froms), froms
    final = text[text.rindex("\nFROM ") :]
    assert "\nUSER delaygcs" in final and "HEALTHCHECK" in final and "/health" in final
    assert "curl" not in text
    assert 'ENTRYPOINT ["delaygcs"]' in final

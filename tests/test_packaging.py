"""The lock, the package and the command line as a fresh install sees them.

- ``requirements-lock.txt`` pins every dependency ``pyproject.toml`` names (runtime, every
  extra, the build system), each inside its range, and the venv ``make`` built from it holds
  exactly the lock's versions;
- the wheel holds the packages and the viewer's files, the licence, and not ``bench``, and its
  build warns about nothing;
- ``delaygcs --version``, a missing extra and ``delaygcs bench`` outside a checkout each give
  one plain line.
"""

from __future__ import annotations

import importlib.metadata as md
import os
import re
import shutil
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest
from packaging.requirements import Requirement

REPO_ROOT = Path(__file__).resolve().parents[1]
LOCK = REPO_ROOT / "requirements-lock.txt"
PYPROJECT = tomllib.loads((REPO_ROOT / "pyproject.toml").read_text())
MAKE_STAMP = ".test-installed"
"""The file `make` leaves in a venv it installed from the lock (Makefile)."""


def _normalise(name: str) -> str:
    """PEP 503 normal form of a distribution name."""
    return re.sub(r"[-_.]+", "-", name).lower()


def _lock_pins() -> dict[str, str]:
    pins: dict[str, str] = {}
    for raw in LOCK.read_text().splitlines():
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        name, sep, version = line.partition("==")
        assert sep and version and ";" not in line, f"lock line is not NAME==VERSION: {raw!r}"
        key = _normalise(name)
        assert key not in pins, f"{name} pinned twice in the lock"
        pins[key] = version.strip()
    return pins


def _declared() -> list[tuple[str, Requirement]]:
    """(where, requirement) for every dependency pyproject.toml names."""
    project = PYPROJECT["project"]
    out = [("dependencies", Requirement(r)) for r in project["dependencies"]]
    for extra, reqs in project["optional-dependencies"].items():
        out += [(f"extra {extra!r}", Requirement(r)) for r in reqs]
    out += [("build-system", Requirement(r)) for r in PYPROJECT["build-system"]["requires"]]
    return out


def test_lock_pins_every_declared_dependency_inside_its_range() -> None:
    pins = _lock_pins()
    problems = []
    for where, req in _declared():
        if req.marker is not None and not req.marker.evaluate():
            continue
        pinned = pins.get(_normalise(req.name))
        if pinned is None:
            problems.append(f"{where}: {req} is not in the lock")
        elif not req.specifier.contains(pinned, prereleases=True):
            problems.append(f"{where}: the lock pins {req.name}=={pinned}, outside {req}")
    assert not problems, "run `make lock`:\n" + "\n".join(problems)


def test_lock_pins_what_the_declared_extras_of_dependencies_pull_in() -> None:
    # e.g. dask[distributed] needs distributed: read the installed metadata of such packages
    pins = _lock_pins()
    missing = []
    for where, req in _declared():
        if not req.extras:
            continue
        try:
            requires = md.requires(req.name) or []
        except md.PackageNotFoundError:
            continue
        for spec in map(Requirement, requires):
            wanted = spec.marker is not None and any(
                spec.marker.evaluate({"extra": e}) for e in req.extras
            )
            if wanted and _normalise(spec.name) not in pins:
                missing.append(f"{where}: {req} needs {spec.name}, which the lock lacks")
    assert not missing, "\n".join(missing)


def test_lock_states_how_it_was_made() -> None:
    head = LOCK.read_text().splitlines()[:3]
    assert any("make lock" in line for line in head), head
    assert any(re.search(r"Python 3\.\d+", line) for line in head), head


def test_venv_made_by_make_holds_exactly_the_locked_versions() -> None:
    # only where `make` installed this interpreter's environment from the lock; `make
    # test-latest` and a user's own environment are unlocked on purpose
    if not (Path(sys.prefix) / MAKE_STAMP).exists():
        pytest.skip(f"{sys.prefix} is not a venv that make installed from the lock")
    pins = _lock_pins()
    installed = {
        _normalise(d.metadata["Name"]): d.version
        for d in md.distributions()
        if _normalise(d.metadata["Name"]) != "delaygcs"
    }
    assert installed, "no distributions found"
    off = {n: (v, pins.get(n)) for n, v in installed.items() if pins.get(n) != v}
    assert not off, f"installed (version, locked version) that differ: {off}"
    for name in ("numpy", "scipy", "clarabel", "pymavlink", "fastapi", "uvicorn", "pydantic"):
        assert installed[name] == pins[name], name


SDIST_FILES = ("pyproject.toml", "README.md", "LICENSE", "gcs", "vehicle_sim", "api")
"""What a build of the package reads (docker/Dockerfile copies the same)."""


@pytest.fixture(scope="module")
def wheel(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, str]:
    """The project's wheel, built from a copy of its sources with this environment's
    setuptools (a build in the checkout would leave build/ there); (path, build output)."""
    src = tmp_path_factory.mktemp("src")
    for name in SDIST_FILES:
        path = REPO_ROOT / name
        if path.is_dir():
            shutil.copytree(path, src / name, ignore=shutil.ignore_patterns("__pycache__"))
        else:
            shutil.copy2(path, src / name)
    out = tmp_path_factory.mktemp("wheel")
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "--no-deps",
            "--no-build-isolation",
            "--disable-pip-version-check",
            "-v",
            "-w",
            str(out),
            str(src),
        ],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    (path,) = out.glob("delaygcs-*.whl")
    return path, proc.stdout + proc.stderr


def test_wheel_holds_the_packages_the_viewer_and_the_licence_but_not_bench(
    wheel: tuple[Path, str],
) -> None:
    path, _ = wheel
    names = zipfile.ZipFile(path).namelist()
    tops = {n.split("/", 1)[0] for n in names if "/" in n and ".dist-info" not in n}
    assert tops == {"gcs", "vehicle_sim", "api"}, tops
    for f in ("viewer.html", "viewer.js", "viewer.css"):
        assert f"api/static/{f}" in names, f
    # every module of the checkout ships: a subpackage left out of the packages list
    # installs fine in editable mode and fails only in the wheel (the image, a user's pip)
    sources = {
        p.relative_to(REPO_ROOT).as_posix()
        for top in ("gcs", "vehicle_sim", "api")
        for p in (REPO_ROOT / top).rglob("*.py")
        if "__pycache__" not in p.parts
    }
    assert sources <= set(names), sorted(sources - set(names))
    assert any(n.endswith(".dist-info/licenses/LICENSE") for n in names), names
    metadata = next(n for n in names if n.endswith(".dist-info/METADATA"))
    text = zipfile.ZipFile(path).read(metadata).decode()
    assert "License-Expression: MIT" in text
    assert f"Version: {md.version('delaygcs')}" in text


def test_wheel_build_warns_about_nothing_of_ours(wheel: tuple[Path, str]) -> None:
    _, output = wheel
    for text in (
        "is absent from the `packages` configuration",
        "absent from the packages",
        "SetuptoolsDeprecationWarning",
        "License classifiers are deprecated",
    ):
        assert text not in output, output[-3000:]


def _delaygcs(
    *args: str, cwd: Path | None = None, env: dict[str, str] | None = None
) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "gcs.cli", *args],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
        cwd=cwd,
        env=env,
    )


def test_version_is_the_distributions() -> None:
    proc = _delaygcs("--version")
    assert proc.returncode == 0 and proc.stdout.strip() == f"delaygcs {md.version('delaygcs')}"


def test_a_missing_extra_is_one_line_that_names_it(tmp_path: Path) -> None:
    # dask absent (the outside world, faked by blocking its import): no traceback, exit 2
    code = (
        "import sys; sys.modules['dask'] = None\n"
        "from gcs.cli.main import main\n"
        f"sys.exit(main(['campaign', '--missions', '2', '--out', {str(tmp_path)!r}]))\n"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=False
    )
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.strip() == (
        "delaygcs campaign: needs the 'campaign' extra: pip install 'delaygcs[campaign]'"
    )
    assert not list(tmp_path.iterdir())


def test_bench_outside_a_checkout_says_so_plainly(wheel: tuple[Path, str], tmp_path: Path) -> None:
    # the wheel unpacked somewhere else has gcs but no bench/ beside it
    path, _ = wheel
    site = tmp_path / "site"
    zipfile.ZipFile(path).extractall(site)
    env = {**os.environ, "PYTHONPATH": str(site)}
    proc = _delaygcs("bench", "mpc", cwd=tmp_path, env=env)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    (line,) = proc.stderr.strip().splitlines()
    assert line.startswith("delaygcs bench: the benchmarks are the bench/ folder"), line
    assert "make bench" in line


def test_bench_from_the_checkout_lists_the_benchmarks() -> None:
    proc = _delaygcs("bench", "--help", cwd=Path("/"))
    assert proc.returncode == 0, proc.stderr
    assert "gcs_cycle" in proc.stdout and "--mpc-steps" in proc.stdout

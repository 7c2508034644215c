"""The packages are layers (ARCHITECTURE.md): no module imports a layer above its own; and
no module or function grows past a size a reader can hold.

base < core < link < live, vehicle_sim < experiments, api < bench < cli. Every import
counts, function-local ones included; layers side by side (live and vehicle_sim,
experiments and api) do not import each other.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("gcs", "vehicle_sim", "api", "bench")

LAYERS: tuple[tuple[str, int, tuple[str, ...]], ...] = (
    # (layer, rank, module prefixes), most specific prefixes first
    ("cli", 6, ("gcs.cli",)),
    ("bench", 5, ("bench",)),
    ("experiments", 4, ("gcs.experiments",)),
    ("api", 4, ("api",)),
    ("live", 3, ("gcs.live",)),
    ("vehicle_sim", 3, ("vehicle_sim",)),
    ("link", 2, ("gcs.link",)),
    ("core", 1, ("gcs.core",)),
    ("base", 0, ("gcs",)),
)


def layer_of(module: str) -> tuple[str, int] | None:
    """(layer, rank) of a module of ours; None for a third-party module."""
    for name, rank, prefixes in LAYERS:
        if any(module == p or module.startswith(p + ".") for p in prefixes):
            return name, rank
    return None


def allowed(importer: str, imported: str) -> bool:
    """A module may import its own layer and any layer of a lower rank."""
    src, dst = layer_of(importer), layer_of(imported)
    if src is None or dst is None:
        return True
    return src[0] == dst[0] or dst[1] < src[1]


def module_name(path: Path) -> str:
    parts = list(path.relative_to(REPO_ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def imported_modules(source: str, known: set[str]) -> list[tuple[int, str]]:
    """(line, module) of every import in ``source``, at any depth; ``from p import n``
    names the submodule ``p.n`` when that is one of ``known``. Relative imports are not
    used in this project and count as an error."""
    out = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            assert not node.level, f"line {node.lineno}: relative import"
            base = node.module or ""
            for a in node.names:
                sub = f"{base}.{a.name}"
                out.append((node.lineno, sub if sub in known else base))
    return out


def _all_modules() -> dict[str, Path]:
    mods = {}
    for pkg in PACKAGES:
        for path in sorted((REPO_ROOT / pkg).rglob("*.py")):
            mods[module_name(path)] = path
    return mods


def upward_imports() -> list[str]:
    mods = _all_modules()
    known = set(mods)
    bad = []
    for mod, path in mods.items():
        for line, target in imported_modules(path.read_text(), known):
            if not allowed(mod, target):
                src, dst = layer_of(mod), layer_of(target)
                assert src is not None and dst is not None
                rel = path.relative_to(REPO_ROOT)
                bad.append(f"{rel}:{line}: {mod} ({src[0]}) imports {target} ({dst[0]})")
    return bad


def test_no_module_imports_a_layer_above_its_own() -> None:
    bad = upward_imports()
    assert not bad, "upward imports:\n" + "\n".join(bad)


def test_every_module_is_in_a_layer() -> None:
    assert all(layer_of(m) is not None for m in _all_modules())


@pytest.mark.parametrize(
    ("importer", "source", "ok"),
    [
        ("gcs.core.mpc", "from gcs import thesis\nimport numpy", True),
        ("gcs.core.mpc", "def f():\n    from gcs.live.runner import MissionRunner\n", False),
        ("gcs.link.adsb", "from gcs.core.mission import IntruderMeasurement", True),
        ("vehicle_sim.runner", "from gcs.experiments import loop", False),
        ("gcs.live.runner", "import vehicle_sim.autopilot", False),
        ("api.service", "from gcs.live.runner import MissionRunner", True),
        ("api.service", "from gcs.experiments.evaluate import evaluate", False),
        ("bench.cli", "from gcs.cli import main", False),
        ("gcs.cli.run", "from bench import bench_mpc", True),
    ],
)
def test_the_rule_on_examples(importer: str, source: str, ok: bool) -> None:
    known = {"gcs.thesis", "gcs.live.runner", "gcs.core.mission", "gcs.experiments.loop",
             "vehicle_sim.autopilot", "gcs.experiments.evaluate", "gcs.cli.main"}  # fmt: skip
    verdicts = [allowed(importer, t) for _, t in imported_modules(source, known)]
    assert all(verdicts) is ok, verdicts


MAX_MODULE_LINES = 1000
MAX_FUNCTION_LINES = 120


def test_no_module_over_1000_lines_and_no_function_over_120() -> None:
    # sizes a reader can hold: long modules and functions are where several jobs hide
    too_long = []
    for mod, path in _all_modules().items():
        source = path.read_text()
        if (n := source.count("\n")) > MAX_MODULE_LINES:
            too_long.append(f"{mod}: {n} lines")
        for node in ast.walk(ast.parse(source)):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                assert node.end_lineno is not None
                length = node.end_lineno - node.lineno + 1
                if length > MAX_FUNCTION_LINES:
                    too_long.append(f"{mod}.{node.name}: {length} lines")
    assert not too_long, "\n".join(too_long)

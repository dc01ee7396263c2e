"""Dependencies point one way: the library never pulls in the service."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

ILPO = Path(__file__).resolve().parents[1] / "ilpo"
SERVICE_MODULES = ("fastapi", "sqlmodel", "starlette", "uvicorn", "sqlalchemy", "app")


@pytest.fixture(scope="module")
def fresh_imports() -> dict[str, object]:
    """One fresh interpreter (importing torch & co. costs seconds of CPU each time) that, in
    order: imports a training run's modules and builds the CLI's parser (noting scipy and
    fastcluster), imports each old module path (noting any that did not warn or is not its
    moved module), imports every ilpo module (noting the service modules loaded). Old paths
    come before the rest: nothing imports them (test_the_project_imports_no_old_module_path),
    so they are first imported there."""
    from ilpo._moved import MOVED

    modules = sorted(
        ".".join(p.relative_to(ILPO.parent).with_suffix("").parts)
        for p in ILPO.rglob("*.py")
        if p.name != "__main__.py"
    )
    code = (
        "import importlib, json, sys, warnings\n"
        "import ilpo.running.pipeline, ilpo.cli\n"
        "ilpo.cli.build_parser()\n"
        "heavy = sorted(m for m in sys.modules if m.split('.')[0] in ('scipy', 'fastcluster'))\n"
        "moved_bad = []\n"
        "warnings.simplefilter('error')\n"
        f"moved = {MOVED!r}\n"
        "for old, new in moved.items():\n"
        "    try:\n"
        "        importlib.import_module(old)\n"
        "        moved_bad.append(old + ' did not warn')\n"
        "    except DeprecationWarning:\n"
        "        pass\n"
        "warnings.simplefilter('ignore')\n"
        "for old, new in moved.items():\n"
        "    if importlib.import_module(old) is not importlib.import_module(new):\n"
        "        moved_bad.append(old + ' is not ' + new)\n"
        "from ilpo.data import Transitions\n"
        "from ilpo.data.datasets import Transitions as T\n"
        "from ilpo.paper import PAPER_TABLE1\n"
        "from ilpo.paper.tables import PAPER_TABLE1 as P\n"
        "if not (Transitions is T and PAPER_TABLE1 is P):\n"
        "    moved_bad.append('re-exports differ')\n"
        f"for m in {modules!r}: importlib.import_module(m.removesuffix('.__init__'))\n"
        f"bad = sorted(m for m in sys.modules if m.split('.')[0] in {SERVICE_MODULES!r})\n"
        "print(json.dumps({'heavy': heavy, 'moved': moved_bad, 'service': bad}))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_importing_every_ilpo_module_loads_no_service_module(
    fresh_imports: dict[str, object],
) -> None:
    assert fresh_imports["service"] == []


def test_a_training_run_imports_no_clustering_library(fresh_imports: dict[str, object]) -> None:
    # Only a run with a mode prior clusters: the worker (and `ilpo run`) need not pay for
    # scipy's import.
    assert fresh_imports["heavy"] == []


def test_no_ilpo_source_imports_the_service_layer() -> None:
    pattern = re.compile(r"^\s*(from|import)\s+(fastapi|sqlmodel|starlette|uvicorn|app)\b", re.M)
    offenders = [str(p) for p in ILPO.rglob("*.py") if pattern.search(p.read_text())]
    assert offenders == []


def test_config_and_envs_import_without_torch() -> None:
    # The service validates run configs in its own process, which must stay free of torch.
    code = (
        "import sys, ilpo.config, ilpo.environments.registry, ilpo.data.datasets\n"
        "print('torch' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_expert_catalog_imports_without_torch() -> None:
    code = "import sys, ilpo.experts; ilpo.experts.shipped_experts(); print('torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_old_module_paths_resolve_to_the_moved_modules(
    fresh_imports: dict[str, object],
) -> None:
    # For one release `import ilpo.models` etc. is the moved module itself, with a warning.
    assert fresh_imports["moved"] == []


def test_the_project_imports_no_old_module_path() -> None:
    from ilpo._moved import MOVED

    root = ILPO.parent
    names = "|".join(re.escape(old) for old in MOVED)
    pattern = re.compile(
        rf"^\s*(from|import)\s+({names})\b|^\s*from ilpo import .*\b("
        + "|".join(old.split(".")[1] for old in MOVED)
        + r")\b",
        re.M,
    )
    sources = [
        p
        for folder in ("ilpo", "app", "tests", "bench", "experiments", "examples")
        for p in (root / folder).rglob("*.py")
        if p.name != "_moved.py"
    ]
    offenders = [str(p.relative_to(root)) for p in sources if pattern.search(p.read_text())]
    assert offenders == []


def _imports(path: Path, modules: set[str]) -> set[str]:
    """The project modules ``path`` imports, at the top, inside functions or under
    ``if TYPE_CHECKING:`` (each is a dependency a reader follows)."""
    import ast

    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.add(node.module)
            found.update(f"{node.module}.{alias.name}" for alias in node.names)
    return found & modules


@pytest.mark.parametrize("package", ["ilpo", "app"])
def test_no_import_cycles_inside_a_package(package: str) -> None:
    root = ILPO.parent
    paths = {
        ".".join(p.relative_to(root).with_suffix("").parts).removesuffix(".__init__"): p
        for p in (root / package).rglob("*.py")
    }
    modules = set(paths)
    # a module importing its own package (``from ilpo import native`` in ilpo.native.ops) is
    # the package's __init__, loaded first anyway: not an edge of a cycle
    graph = {
        m: {d for d in _imports(p, modules) if d != m and not m.startswith(d + ".")}
        for m, p in paths.items()
    }
    cycles = []
    state: dict[str, int] = {}  # 1: on the current path, 2: done

    def visit(m: str, path: list[str]) -> None:
        state[m] = 1
        for d in sorted(graph[m]):
            if state.get(d) == 1:
                cycles.append([*path[path.index(d) :], d])
            elif d not in state:
                visit(d, [*path, d])
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m, [m])
    assert cycles == [], "\n".join(" -> ".join(c) for c in cycles)

"""The core install is the library: ``import ilpo`` and ``ilpo run`` need none of the extras,
and a subcommand whose extra is missing says which in one line (exit 2); every third-party
import of ``ilpo`` and ``app`` is declared in pyproject.toml."""

from __future__ import annotations

import ast
import json
import os
import subprocess
import sys
import tomllib
from collections.abc import Mapping
from functools import cache
from importlib import metadata
from pathlib import Path

import pytest
from packaging.requirements import Requirement

REPO = Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((REPO / "pyproject.toml").read_text())
SERVICE_MODULES = (
    "fastapi", "starlette", "uvicorn", "sqlmodel", "sqlalchemy", "alembic", "httpx", "plotly",
    "pydantic_settings",
)  # fmt: skip
EXPERT_MODULES = ("stable_baselines3",)
TINY_RUN_FLAGS = [
    "--env", "CartPole-v1", "--method", "ilpo-mp", "--expert", "deterministic", "--seed", "0",
    "--dataset-size", "300", "--pretrain.epochs", "1", "--latent.epochs", "1",
    "--remap.steps", "60", "--remap.eval-every", "30", "--remap.final-episodes", "1", "--quiet",
]  # fmt: skip

# A core install, simulated: these modules cannot be found (find_spec and import both fail).
BLOCKER = """
import sys
BLOCKED = set(sys.argv[1].split(","))
class Blocker:
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in BLOCKED:
            raise ModuleNotFoundError(f"No module named {name!r}", name=name)
        return None
sys.meta_path.insert(0, Blocker())
del sys.argv[1]
"""


def core_python(code: str, *args: str, tmp_path: Path) -> subprocess.CompletedProcess[str]:
    """Runs ``code`` in a fresh interpreter that cannot import the service's or the experts'
    packages, as after ``pip install ilpo-studio`` without extras."""
    blocked = ",".join((*SERVICE_MODULES, *EXPERT_MODULES))
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]),
        "ILPO_DATA_DIR": str(tmp_path / "data"),
    }
    return subprocess.run(
        [sys.executable, "-c", BLOCKER + code, blocked, *args],
        capture_output=True, text=True, timeout=240, env=env, cwd=tmp_path, check=False,
    )  # fmt: skip


CLI = "import sys; from app.cli import main; sys.exit(main(sys.argv[1:]))"


@pytest.mark.parametrize(
    ("argv", "extra", "module"),
    [
        (["serve"], "service", "fastapi"),
        (["serve", "--port", "8123"], "service", "uvicorn"),
        (["expert", "train", "--env", "CartPole-v1"], "experts", "stable_baselines3"),
    ],
)
def test_a_subcommand_without_its_extra_is_refused_in_one_line(
    argv: list[str], extra: str, module: str, tmp_path: Path
) -> None:
    done = core_python(CLI, *argv, tmp_path=tmp_path)
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1, done.stderr  # one line, no traceback
    assert f"[{extra}] extra" in lines[0] and f"ilpo-studio[{extra}]" in lines[0]
    assert module in lines[0] and lines[0].startswith(
        f"ilpo {' '.join(argv[: 2 if extra == 'experts' else 1])}:"
    )


def test_with_the_extras_nothing_is_refused() -> None:
    from app.cli import missing_extra

    for argv in (["serve"], ["expert", "train"], ["run"], ["sweep"], []):
        assert missing_extra(argv) is None


@pytest.mark.slow  # ~10 s idle: the AST test below checks the same imports statically
def test_the_library_imports_whole_without_the_extras(tmp_path: Path) -> None:
    """Every module of ``ilpo`` imports without the service and stable-baselines3 (those that
    need an optional package import it where they use it)."""
    code = """
import importlib, pkgutil, ilpo
names = [m.name for m in pkgutil.walk_packages(ilpo.__path__, "ilpo.")]
for name in names:
    importlib.import_module(name)
import app.cli  # the console script's module
assert not any(m.split(".")[0] in BLOCKED for m in sys.modules)
print(len(names))
"""
    done = core_python(code, tmp_path=tmp_path)
    assert done.returncode == 0, done.stderr
    assert int(done.stdout.strip()) > 50


@pytest.mark.slow
def test_ilpo_run_on_cartpole_without_the_extras(tmp_path: Path) -> None:
    out = tmp_path / "run"
    done = core_python(CLI, "run", *TINY_RUN_FLAGS, "--out", str(out), tmp_path=tmp_path)
    assert done.returncode == 0, done.stderr[-3000:]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "succeeded" and summary["native"]["path"] == "torch"


# ---------------------------------------------------------------- every import declared


def third_party_imports(package: str) -> dict[str, bool]:
    """Top-level module names ``package`` imports that are neither stdlib nor the project's,
    each with whether some import of it runs at module import time (not inside a function)."""
    found: dict[str, bool] = {}
    own = {"ilpo", "app"}
    for path in (REPO / package).rglob("*.py"):
        tree = ast.parse(path.read_text(), str(path))
        nested: set[int] = set()
        for node in ast.walk(tree):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                nested.update(id(n) for n in ast.walk(node) if n is not node)
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            else:
                continue
            for name in names:
                top = name.split(".")[0]
                if top in sys.stdlib_module_names or top in own or top == "__future__":
                    continue
                found[top] = found.get(top, False) or id(node) not in nested
    return found


def declared(*extras: str) -> set[str]:
    """Distribution names (normalized) required by the core and ``extras``."""
    project = PYPROJECT["project"]
    requirements = list(project["dependencies"])
    for extra in extras:
        requirements += project["optional-dependencies"][extra]
    names = {Requirement(r).name.lower().replace("_", "-") for r in requirements}
    return names - {"ilpo-studio"}


@cache
def _owners() -> Mapping[str, list[str]]:
    return metadata.packages_distributions()


def distributions_of(module: str) -> set[str]:
    dists = _owners().get(module, [])
    return {d.lower().replace("_", "-") for d in dists}


def test_the_library_imports_only_the_core_at_import_time() -> None:
    core = declared()
    for module, at_import in third_party_imports("ilpo").items():
        owners = distributions_of(module)
        assert owners, f"ilpo imports {module}, which no installed distribution provides"
        if at_import:
            assert owners & core, f"ilpo imports {module} at import time: not a core dependency"
        else:
            everything = declared(*PYPROJECT["project"]["optional-dependencies"])
            assert owners & everything, f"ilpo imports {module}, declared nowhere"


def test_the_service_imports_are_declared_by_its_extra() -> None:
    service = declared("service", "experts", "ray", "postgres")
    for module, _ in third_party_imports("app").items():
        owners = distributions_of(module)
        assert owners, f"app imports {module}, which no installed distribution provides"
        # starlette comes with fastapi, which pins it: the API is fastapi's
        if module == "starlette":
            owners |= {"fastapi"}
        assert owners & service, f"app imports {module}: declare its distribution"


def test_python_3_11_is_required() -> None:
    from packaging.specifiers import SpecifierSet

    spec = SpecifierSet(PYPROJECT["project"]["requires-python"])
    assert "3.10" not in spec and "3.11" in spec and "3.12" in spec
    setup = (REPO / "scripts" / "setup.sh").read_text()
    assert "(3, 11) <= sys.version_info[:2]" in setup and "python3.10" not in setup


# ---------------------------------------------------------------- a fresh virtual environment


def core_closure() -> list[metadata.Distribution]:
    """The installed distributions the core requirements pull in, transitively (markers and
    extras evaluated): what ``pip install ilpo-studio`` without extras installs."""
    seen: dict[str, metadata.Distribution] = {}
    done: set[tuple[str, tuple[str, ...]]] = set()
    todo: list[tuple[Requirement, str]] = [
        (Requirement(r), "") for r in PYPROJECT["project"]["dependencies"]
    ]
    while todo:
        req, extra = todo.pop()  # extra: the one of the parent's that asked for req
        if req.marker is not None and not req.marker.evaluate({"extra": extra}):
            continue
        key = (req.name.lower().replace("_", "-"), tuple(sorted(req.extras)))
        if key in done:
            continue
        done.add(key)
        dist = seen.setdefault(key[0], metadata.distribution(req.name))
        for sub in dist.requires or []:
            todo += [(Requirement(sub), e) for e in ("", *req.extras)]
    return list(seen.values())


def site_of(dists: list[metadata.Distribution], directory: Path) -> None:
    """``directory`` holding only ``dists`` (links to their installed files' top entries)."""
    directory.mkdir()
    for dist in dists:
        base = Path(str(dist.locate_file("")))
        for file in dist.files or []:
            top = file.parts[0]
            if top in ("..", "__pycache__") or top.endswith(".pth"):
                continue
            link = directory / top
            if not link.exists() and (base / top).exists():
                link.symlink_to(base / top)


@pytest.mark.slow
def test_a_fresh_venv_with_the_core_install_runs_cartpole_and_refuses_serve(
    tmp_path: Path,
) -> None:
    """``pip install .`` (no extras) into a fresh venv whose only other packages are the core
    requirements' distributions (linked from this environment: no download), then ``ilpo``:
    ``pip check`` finds every requirement met, ``ilpo run`` trains CartPole with the shipped
    expert, ``ilpo serve`` is refused in one line."""
    import shutil
    import venv

    source = tmp_path / "src"  # the checkout's packaged files, so the build writes nothing here
    source.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(REPO / name, source / name)
    ignore = shutil.ignore_patterns("__pycache__", "prebuilt", "*.pyc")
    for name in ("ilpo", "app", "static"):
        shutil.copytree(REPO / name, source / name, ignore=ignore)
    wheels = tmp_path / "wheels"
    built = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q",
         "-w", str(wheels), str(source)],
        capture_output=True, text=True, timeout=300, check=False,
    )  # fmt: skip
    assert built.returncode == 0, built.stderr
    env_dir = tmp_path / "venv"
    venv.create(env_dir, with_pip=True)
    python = env_dir / "bin" / "python"
    purelib = subprocess.run(
        [python, "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"],
        capture_output=True, text=True, check=True,
    ).stdout.strip()  # fmt: skip
    # ensurepip's setuptools (3.11) would shadow the one the closure has (torch requires it)
    subprocess.run([python, "-m", "pip", "uninstall", "-q", "-y", "setuptools"], check=True)
    site_of(core_closure(), tmp_path / "core-site")
    (Path(purelib) / "core-site.pth").write_text(str(tmp_path / "core-site") + "\n")
    (wheel,) = wheels.glob("ilpo_studio-*.whl")
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    env["ILPO_DATA_DIR"] = str(tmp_path / "data")
    install = subprocess.run(
        [python, "-m", "pip", "install", "-q", "--no-deps", "--no-index", str(wheel)],
        capture_output=True, text=True, timeout=300, env=env, check=False,
    )  # fmt: skip
    assert install.returncode == 0, install.stderr
    check = subprocess.run(
        [python, "-m", "pip", "check"], capture_output=True, text=True, env=env, check=False
    )
    assert check.returncode == 0, check.stdout + check.stderr  # the core requirements, all met
    for module in (*SERVICE_MODULES, *EXPERT_MODULES):
        probe = f"import importlib.util as u; assert u.find_spec({module!r}) is None"
        assert subprocess.run([python, "-c", probe], env=env, check=False).returncode == 0

    ilpo = env_dir / "bin" / "ilpo"
    out = tmp_path / "run"
    run = subprocess.run(
        [ilpo, "run", *TINY_RUN_FLAGS, "--out", str(out)],
        capture_output=True, text=True, timeout=600, env=env, cwd=tmp_path, check=False,
    )  # fmt: skip
    assert run.returncode == 0, run.stderr[-3000:]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "succeeded" and summary["final_return"] > 0
    assert "site-packages" in subprocess.run(
        [python, "-c", "import ilpo; print(ilpo.__file__)"],
        capture_output=True, text=True, env=env, cwd=tmp_path, check=True,
    ).stdout  # the installed package, not the checkout  # fmt: skip

    serve = subprocess.run(
        [ilpo, "serve"], capture_output=True, text=True, timeout=60, env=env, check=False
    )
    assert serve.returncode == 2
    (line,) = serve.stderr.strip().splitlines()
    assert line.startswith("ilpo serve: needs the [service] extra")


# ---------------------------------------------------------------- setup's bytecode


def test_setup_compiles_the_listed_directories_only(tmp_path: Path) -> None:
    """scripts/setup.sh writes the bytecode of the directories the suite imports from
    (scripts/bytecode-dirs.txt, read off a run under PYTHONPYCACHEPREFIX), not of all 18,000
    installed modules: a listed directory's modules compiled, an unlisted one's left to first
    import, a listed directory this install lacks skipped."""
    import importlib.util

    sys.path.insert(0, str(REPO / "scripts"))
    try:
        import bytecode_dirs
    finally:
        sys.path.remove(str(REPO / "scripts"))
    site = tmp_path / "site"
    for rel in ("pkg/a.py", "pkg/sub/b.py", "unused/c.py", "top.py"):
        (site / rel).parent.mkdir(parents=True, exist_ok=True)
        (site / rel).write_text("X = 1\n")
    # what a run under PYTHONPYCACHEPREFIX leaves: bytecode under each source's own path
    prefix = tmp_path / "prefix"
    for rel in ("pkg/a.cpython-311.pyc", "pkg/sub/b.cpython-311.pyc", "top.cpython-311.pyc"):
        pyc = prefix / site.relative_to(site.anchor) / rel
        pyc.parent.mkdir(parents=True, exist_ok=True)
        pyc.write_bytes(b"")
    assert bytecode_dirs.imported_dirs(prefix, site) == [".", "pkg", "pkg/sub"]
    listing = tmp_path / "dirs.txt"
    listing.write_text("# a comment\npkg\nnot-installed\n\n.\n")
    files = bytecode_dirs.listed_files(site, listing)
    assert files == [site / "pkg" / "a.py", site / "top.py"]  # not pkg/sub: one level each
    bytecode_dirs.compile_listed(site, listing)
    compiled = {
        p for p in site.rglob("*.py") if Path(importlib.util.cache_from_source(str(p))).exists()
    }
    assert compiled == set(files)

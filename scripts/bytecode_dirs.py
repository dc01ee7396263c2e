"""The installed packages' directories that the test suite imports from, for scripts/setup.sh.

setup.sh writes the bytecode of these directories only (``compileall -l``, on every core):
of the ~18,700 modules the extras install, the suite imports ~5,500 from ~800 directories
(ray's, torch's, sympy's, plotly's many others it never touches). Compiling everything cost
about 60 s of setup on 2 cores; leaving all of it to first imports moved ~20 s of compiling
into the test run. A directory missing from the list is compiled on first import, as before:
a stale list makes the run a little slower, never wrong.

    .venv/bin/python scripts/bytecode_dirs.py                # runs the suite, writes the list
    .venv/bin/python scripts/bytecode_dirs.py -- tests/test_pipeline.py   # a narrower run
    .venv/bin/python scripts/bytecode_dirs.py --compile      # setup.sh: compiles the list

It runs ``scripts/test.sh`` (with any arguments after ``--``) with ``PYTHONPYCACHEPREFIX`` set
to an empty directory: every Python process of the run (servers, workers, CLIs inherit it)
writes the bytecode of what it imports there, under the source file's own path, and the
directories under site-packages are the list.
"""

from __future__ import annotations

import argparse
import compileall
import os
import subprocess
import sys
import sysconfig
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
LIST = REPO / "scripts" / "bytecode-dirs.txt"
HEADER = (
    "# site-packages directories the default test suite imports from (scripts/bytecode_dirs.py);\n"
    "# scripts/setup.sh compiles these only. One path per line, relative to site-packages.\n"
)


def imported_dirs(prefix: Path, site: Path) -> list[str]:
    """Directories (relative to ``site``) holding a module compiled under ``prefix``."""
    root = prefix / site.relative_to(site.anchor)
    found = set()
    for pyc in root.rglob("*.pyc"):
        found.add(pyc.parent.relative_to(root).as_posix())
    return sorted(found)


def listed_files(site: Path, listing: Path = LIST) -> list[Path]:
    """The ``.py`` files directly in the listed directories that exist (a missing one is
    skipped: another version of a package)."""
    files: list[Path] = []
    for line in listing.read_text().splitlines():
        line = line.strip()
        if line and not line.startswith("#") and (site / line).is_dir():
            files += sorted((site / line).glob("*.py"))
    return files


def _compile(path: Path) -> bool:
    return bool(compileall.compile_file(path, quiet=2))  # skips a file whose bytecode is current


def compile_listed(site: Path, listing: Path = LIST) -> int:
    """Writes the bytecode of the listed directories on every core: one pool for all of them
    (``compileall -l`` with many directories starts a pool per directory)."""
    from concurrent.futures import ProcessPoolExecutor

    files = listed_files(site, listing)
    with ProcessPoolExecutor() as pool:
        # some packages ship files for other Pythons (torch's py312 helpers): pip skips those too
        list(pool.map(_compile, files, chunksize=64))
    return len(files)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("pytest_args", nargs="*", help="after --: what scripts/test.sh runs")
    parser.add_argument("--compile", action="store_true", help="compile the listed directories")
    args = parser.parse_args(argv)
    site = Path(sysconfig.get_paths()["purelib"])
    if args.compile:
        if not LIST.exists():
            compileall.compile_dir(site, quiet=2, workers=0)  # no list: everything
            return 0
        compile_listed(site)
        return 0
    with tempfile.TemporaryDirectory(prefix="pyc-") as tmp:
        env = {**os.environ, "PYTHONPYCACHEPREFIX": tmp}
        done = subprocess.run([str(REPO / "scripts" / "test.sh"), *args.pytest_args], env=env)
        dirs = imported_dirs(Path(tmp), site)
    if not dirs:
        print("no module was imported from site-packages: nothing written", file=sys.stderr)
        return 1
    LIST.write_text(HEADER + "".join(f"{d}\n" for d in dirs))
    print(f"wrote {len(dirs)} directories to {LIST.name} (the suite's exit: {done.returncode})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

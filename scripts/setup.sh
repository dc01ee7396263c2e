#!/usr/bin/env bash
# Sets up .venv at the repository root: torch's CPU build first (a bare torch requirement
# would pull a multi-GB CUDA build), then the project with every extra: the service, expert
# training, dev, Ray, Minari and PostgreSQL.
# Idempotent: a stamp of the inputs skips the installs when nothing changed.
set -euo pipefail
cd "$(dirname "$0")/.."

TORCH_SPEC=${TORCH_SPEC:-torch==2.13.0}
pick_python() {
  for candidate in "${PYTHON:-}" python3.11 python3.12 python3; do
    [ -n "$candidate" ] || continue
    if command -v "$candidate" >/dev/null 2>&1 &&
      "$candidate" -c 'import sys; sys.exit(0 if (3, 11) <= sys.version_info[:2] <= (3, 12) else 1)'; then
      echo "$candidate"; return 0
    fi
  done
  echo "setup: needs Python 3.11-3.12 (set PYTHON=...)" >&2
  return 1
}

if [ ! -x .venv/bin/python ]; then
  "$(pick_python)" -m venv .venv
fi
stamp=.venv/.setup-stamp
want=$(cat pyproject.toml scripts/setup.sh | sha256sum | cut -d' ' -f1)
if [ "$(cat "$stamp" 2>/dev/null)" != "$want" ]; then
  # --no-compile: pip writes the bytecode of ~18,000 files one at a time (about 50 s);
  # bytecode_dirs.py below writes it on every core, for the directories the suite imports
  # from only (scripts/bytecode-dirs.txt: ~7,400 files; all of them cost ~60 s on 2 cores,
  # none moved ~20 s of compiling into the test run). The rest compiles on first import.
  pip_install() { .venv/bin/python -m pip install --disable-pip-version-check --no-compile -q "$@"; }
  # TORCH_INDEX_URL (e.g. https://download.pytorch.org/whl/cpu) helps machines without a local wheel.
  if [ -n "${TORCH_INDEX_URL:-}" ]; then
    pip_install "$TORCH_SPEC" --index-url "$TORCH_INDEX_URL"
  else
    pip_install "$TORCH_SPEC"
  fi
  pip_install -e ".[service,experts,dev,ray,minari,postgres]"
  .venv/bin/python scripts/bytecode_dirs.py --compile
  echo "$want" >"$stamp"
fi

# The project's own bytecode, written once: an editable install leaves none, and where
# PYTHONDONTWRITEBYTECODE is set every process (a server, each training worker) would compile
# ilpo/ and app/ again at import (about 0.6 s of CPU each). compileall skips what is current.
.venv/bin/python -m compileall -q -j 0 ilpo app

# The dashboard's JS tooling (biome, typescript: pinned in package-lock.json), when node is present.
if command -v npm >/dev/null 2>&1 && { [ ! -x node_modules/.bin/biome ] || [ ! -x node_modules/.bin/tsc ]; }; then
  npm ci --no-audit --no-fund --loglevel=error
fi

#!/usr/bin/env bash
# Sets everything up and runs the default test suite (pass pytest arguments to narrow it;
# `scripts/test.sh -m slow` runs the long tests). The PostgreSQL tests need Debian's server
# binaries (installed when missing); the Ray cluster test needs the `ray` extra.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
scripts/install-browser.sh
scripts/install-postgres.sh
# The suite starts some 150 Python processes (servers, workers, CLIs): let them keep the
# bytecode of what they import (the tests' own modules too) instead of compiling it each time.
unset PYTHONDONTWRITEBYTECODE
# Ray and PostgreSQL are installed now: their tests fail, not skip, if either is missing.
export ILPO_TEST_REQUIRE_SERVICES=1
# One pytest worker per core, at most 4 (most tests wait on servers, browsers and workers);
# the Ray tests share one worker (tests/conftest.py). `-n 0` as an argument runs serially.
workers=$(nproc)
((workers > 4)) && workers=4
exec .venv/bin/python -m pytest -n "$workers" --dist loadgroup --no-loadscope-reorder "$@"

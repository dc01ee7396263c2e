#!/usr/bin/env bash
# Sets everything up and runs the default test suite (pass pytest arguments to narrow it;
# `scripts/test.sh -m slow` runs the long tests). The PostgreSQL tests need Debian's server
# binaries (installed when missing); the Ray cluster test needs the `ray` extra.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
scripts/install-browser.sh
scripts/install-postgres.sh
# Ray and PostgreSQL are installed now: their tests fail, not skip, if either is missing.
export ILPO_TEST_REQUIRE_SERVICES=1
exec .venv/bin/python -m pytest "$@"

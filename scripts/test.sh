#!/usr/bin/env bash
# Sets everything up and runs the default test suite (pass pytest arguments to narrow it;
# `scripts/test.sh -m slow` runs the long tests).
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
scripts/install-browser.sh
exec .venv/bin/python -m pytest "$@"

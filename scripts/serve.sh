#!/usr/bin/env bash
# Sets everything up and starts the service on SQLite at 127.0.0.1:8000 (arguments go to
# `ilpo serve`, e.g. --port 8080 --max-workers 4).
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
exec .venv/bin/ilpo serve "$@"

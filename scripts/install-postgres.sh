#!/usr/bin/env bash
# The PostgreSQL tests start a throw-away server from Debian's binaries (initdb, pg_ctl) in a
# temp dir; install them when missing. Best effort: without them those tests skip with a reason.
set -euo pipefail
ls /usr/lib/postgresql/*/bin/pg_ctl >/dev/null 2>&1 && exit 0
command -v pg_ctl >/dev/null 2>&1 && exit 0
if ! command -v apt-get >/dev/null 2>&1; then
  echo "install-postgres: no apt-get; install PostgreSQL yourself (or the tests skip)" >&2
  exit 0
fi
SUDO=""
[ "$(id -u)" -eq 0 ] || SUDO="sudo"
# Only the binaries are needed: keep Debian's package from starting a system cluster.
if [ ! -e /usr/sbin/policy-rc.d ]; then
  printf '#!/bin/sh\nexit 101\n' | $SUDO tee /usr/sbin/policy-rc.d >/dev/null
  $SUDO chmod +x /usr/sbin/policy-rc.d
  trap '$SUDO rm -f /usr/sbin/policy-rc.d' EXIT
fi
"$(dirname "$0")/apt-install.sh" postgresql ||
  echo "install-postgres: apt-get install postgresql failed; the PostgreSQL tests will be skipped" >&2

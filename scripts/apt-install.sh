#!/usr/bin/env bash
# Installs Debian packages for the test scripts (install-browser.sh, install-postgres.sh).
# `apt-get update` runs once per hour at most on this machine: a fresh CI machine that needs
# both the browser and PostgreSQL reads the package lists once, not twice.
set -euo pipefail
SUDO=""
[ "$(id -u)" -eq 0 ] || SUDO="sudo"
export DEBIAN_FRONTEND=noninteractive
stamp=${TMPDIR:-/tmp}/ilpo-apt-lists-updated
if [ -z "$(find "$stamp" -mmin -60 2>/dev/null)" ]; then
  $SUDO apt-get update -qq
  touch "$stamp"
fi
$SUDO apt-get install -y -qq --no-install-recommends "$@" >/dev/null

#!/usr/bin/env bash
# The browser tests drive Debian's headless Chromium through chromedriver, and Firefox over
# WebDriver BiDi (no geckodriver needed); Firefox is best effort.
set -euo pipefail
need=()
[ -x /usr/bin/chromium ] && [ -x /usr/bin/chromedriver ] || need+=(chromium chromium-driver)
command -v firefox-esr >/dev/null 2>&1 || command -v firefox >/dev/null 2>&1 || need+=(firefox-esr)
[ ${#need[@]} -gt 0 ] || exit 0
if ! command -v apt-get >/dev/null 2>&1; then
  echo "install-browser: no apt-get; install ${need[*]} yourself" >&2
  exit 0
fi
here="$(dirname "$0")"
if [[ " ${need[*]} " == *" chromium "* ]]; then
  "$here/apt-install.sh" chromium chromium-driver
fi
if [[ " ${need[*]} " == *" firefox-esr "* ]]; then
  "$here/apt-install.sh" firefox-esr ||
    echo "install-browser: firefox-esr unavailable; the Firefox test will be skipped" >&2
fi

"""Debian's headless Chromium under Selenium, shared by the browser tests.

One Chromium session serves every browser test module (``browser`` in conftest.py): a new
session costs seconds on a loaded 2-core machine. Each module gets it on a blank page with
the default window size and an emptied console log.
"""

from __future__ import annotations

import contextlib
import subprocess
from pathlib import Path
from typing import Any

import pytest

REPO = Path(__file__).resolve().parents[1]
CHROMIUM = Path("/usr/bin/chromium")
CHROMEDRIVER = Path("/usr/bin/chromedriver")
WIDTH, HEIGHT = 1280, 900


def ensure_browser() -> None:
    """Installs chromium and chromedriver (scripts/install-browser.sh) when missing."""
    if CHROMIUM.exists() and CHROMEDRIVER.exists():
        return
    script = REPO / "scripts" / "install-browser.sh"
    result = subprocess.run(["bash", str(script)], capture_output=True, text=True, timeout=900)
    if not (CHROMIUM.exists() and CHROMEDRIVER.exists()):
        pytest.fail(
            "the browser test needs Debian's chromium and chromium-driver "
            f"(scripts/install-browser.sh failed: {result.returncode}):\n{result.stderr[-2000:]}"
        )


def new_driver(profile: Path) -> Any:
    ensure_browser()
    from selenium import webdriver
    from selenium.webdriver.chrome.options import Options
    from selenium.webdriver.chrome.service import Service

    options = Options()
    options.binary_location = str(CHROMIUM)
    for arg in (
        "--no-sandbox", "--disable-gpu", "--headless=new", "--disable-background-networking",
        "--disable-component-update", "--disable-sync", "--no-first-run",
        f"--user-data-dir={profile}", f"--window-size={WIDTH},{HEIGHT}",
        "--disable-dev-shm-usage", "--hide-scrollbars",
    ):  # fmt: skip
        options.add_argument(arg)
    options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    driver = webdriver.Chrome(service=Service(str(CHROMEDRIVER)), options=options)
    driver.set_page_load_timeout(30)
    return driver


def reset(driver: Any) -> Any:
    """A blank page at the default size, the console log read out (a module's own start)."""
    driver.get("about:blank")
    driver.set_window_size(WIDTH, HEIGHT)
    with contextlib.suppress(Exception):  # a driver without logs: nothing to drop
        driver.get_log("browser")
    return driver


# When each chart first holds points (its `data-points` set by the page after drawing), and
# where its card stood: recorded by the page's document from its first script on, whatever
# the page's own code does. Install with `Page.addScriptToEvaluateOnNewDocument`.
DRAW_TIMES = """
window.__drawn = {};
new MutationObserver((records) => {
  for (const r of records) {
    const el = r.target;
    if (!el.dataset || !el.dataset.chart || el.dataset.chart in window.__drawn) continue;
    if (Number(el.dataset.points || 0) <= 0) continue;
    const box = el.getBoundingClientRect();
    window.__drawn[el.dataset.chart] = {t: performance.now(), top: box.top + window.scrollY};
  }
}).observe(document, {subtree: true, attributes: true, attributeFilter: ["data-points"]});
"""

# The figures of one load, read once every chart has drawn: `first_view_ms` is when every
# chart whose card starts inside the first screen has drawn, `all_charts_ms` when the last
# one has (both from the navigation's start), plus Navigation Timing's DOMContentLoaded and
# load events, what the metrics reads cost and the API requests (any read twice listed).
LOAD_FIGURES = """
const nav = performance.getEntriesByType('navigation')[0];
const res = performance.getEntriesByType('resource');
const metrics = res.filter(r => r.name.includes('/metrics'));
const plotly = res.find(r => r.name.includes('plotly.min.js'));
const api = res.map(r => r.name.replace(location.origin, '')).filter(n => n.startsWith('/api/'));
const reads = api.filter(n => n !== '/api/health');  // the header polls it every 5 s
const drawn = Object.values(window.__drawn);
const first = drawn.filter(d => d.top < window.innerHeight);
return {
  first_view_ms: Math.round(Math.max(0, ...first.map(d => d.t))),
  first_view_charts: first.length,
  all_charts_ms: Math.round(Math.max(0, ...drawn.map(d => d.t))),
  charts: drawn.length,
  dom_content_loaded_ms: Math.round(nav.domContentLoadedEventEnd),
  load_event_ms: Math.round(nav.loadEventEnd),
  metrics_requests: metrics.length,
  metrics_transfer_bytes: metrics.reduce((a, r) => a + r.transferSize, 0),
  metrics_decoded_bytes: metrics.reduce((a, r) => a + r.decodedBodySize, 0),
  plotly_cached: plotly ? plotly.transferSize === 0 : null,
  api_requests: api.length,
  api_read_twice: [...new Set(reads.filter((n, i) => reads.indexOf(n) !== i))],
};
"""


def goto(page: Any, hash_: str, ready: str, timeout: float = 20) -> None:
    """The router's page change to ``hash_`` in the same document (what a click on a link
    does), then a wait for ``ready`` on the new page: no fresh document, so every module and
    plotly.js are not parsed again. Elements matching ``ready`` before the change are marked,
    so an old page's match does not count; a test run alone (no studio page of this server
    open yet) gets a fresh document. ``page`` is a test_browser.Page."""
    here = "return location.origin === arguments[0] && !!window.__studio?.router"
    if not page.js(here, page.url.rstrip("/")):
        page.d.get(f"{page.url}/{hash_}")
    else:
        page.js(
            "for (const e of document.querySelectorAll(arguments[1])) e.__stale = true;"
            " window.__studio.router.go(arguments[0]);",
            hash_,
            ready,
        )
    page.wait(
        lambda: page.js(
            "const e = document.querySelector(arguments[0]); return !!e && !e.__stale", ready
        ),
        timeout,
        f"{ready} on {hash_}",
    )

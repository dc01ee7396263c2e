"""Load and navigation time of the run page of a finished paper-sized run (headless Chromium).

    python bench/bench_run_page_load.py                          # this checkout, 5 loads
    python bench/bench_run_page_load.py --baseline /tmp/old      # and another checkout
    python bench/bench_run_page_load.py --baseline /tmp/old --trainings 2   # under load
    python bench/bench_run_page_load.py --loads 9 --json out.json

Starts ``ilpo serve`` from each checkout on a fresh data dir, writes the paper-sized external
run of the browser test (20 series of 6,000 points, through the ingest API) and, with
``--trainings N``, submits N real ILPO-MP trainings (MountainCar, the paper's budgets) and
waits until they train: the normal state of a machine that uses the studio, each server
starting its workers at its own CPU priority. Then it opens the run page once (a first
visit: the cache fills), ``--loads`` times in a fresh document (repeat visits), and
``--loads`` times by navigating from the runs page (a click on a run: the same document).

Each load records, from the document's first script on, when every chart first holds points
(tests/chromium.py ``DRAW_TIMES``) and prints the medians: ``first_chart_ms`` (the first chart
drawn), ``first_view_ms`` (every chart on the first screen drawn), ``all_charts_ms`` (the
last chart), DOMContentLoaded, ``revalidated`` (dashboard files a repeat visit asked the
server for again: 304s or full reads; the page itself not counted) and, for navigation,
``nav_first_chart_ms`` / ``nav_first_view_ms`` from the click. Targets (issue 29): first
chart <= 1,000 ms idle and <= 2,000 ms with two trainings, navigation <= 500 ms, nothing
revalidated. The ratios are against ``--baseline`` measured in the same run, one server at a
time.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import signal
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import httpx

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))

CHARTS = ["unique", "return", "usage", "entropy", "latent-loss", "pretrain-loss", "remap-loss",
          "zstar"]  # fmt: skip

# What a repeat visit fetched again: dashboard files (not the API, not the page itself) whose
# transfer was not served from the browser's cache (a 304 or a full read: transferSize > 0).
REVALIDATED = """
return performance.getEntriesByType('resource')
  .filter(r => !r.name.includes('/api/') && r.transferSize > 0)
  .map(r => r.name.replace(location.origin, ''));
"""

# The page's own files (not the API, not the page itself), as the server names them.
STATIC_FILES = """
return performance.getEntriesByType('resource').map(r => new URL(r.name))
  .filter(u => u.origin === location.origin && !u.pathname.startsWith('/api/'))
  .map(u => u.pathname);
"""

TRAINING = {"env": "MountainCar-v0", "method": "ilpo-mp", "expert": "deterministic"}


def _wait_charts(driver: Any, timeout: float = 60) -> None:
    deadline = time.monotonic() + timeout
    while True:
        drawn = driver.execute_script("return Object.keys(window.__drawn || {})")
        if all(c in drawn for c in CHARTS):
            return
        if time.monotonic() > deadline:
            raise SystemExit(f"not every chart drew: {drawn}")
        time.sleep(0.05)


def _start_trainings(url: str, n: int) -> list[int]:
    """``n`` real trainings, returned once each has logged points (torch is busy)."""
    api = httpx.Client(base_url=url, timeout=30)
    ids = [api.post("/api/runs", json={**TRAINING, "seed": s}).json()["id"] for s in range(n)]
    deadline = time.monotonic() + 300
    while True:
        runs = [api.get(f"/api/runs/{i}").json() for i in ids]
        if all(r["status"] == "running" and (r.get("metric_points") or 0) > 0 for r in runs):
            return ids
        if any(r["status"] not in ("queued", "running") for r in runs):
            raise SystemExit(f"a training ended: {[(r['id'], r['status']) for r in runs]}")
        if time.monotonic() > deadline:
            raise SystemExit("the trainings did not start logging within 300 s")
        time.sleep(1)


class Side:
    """One checkout's server (its paper-sized run, its trainings) and its own browser."""

    def __init__(self, name: str, repo: Path, stack: contextlib.ExitStack, trainings: int) -> None:
        import test_browser
        from chromium import DRAW_TIMES, new_driver
        from test_browser import _serve
        from test_browser_dashboard import _paper_run

        self.name, self.repo = name, repo
        root = Path(tempfile.mkdtemp(prefix=f"bench-run-page-{name}-"))
        test_browser.REPO = repo  # _serve starts the server from this checkout
        try:
            self.url = stack.enter_context(_serve(root))
        finally:
            test_browser.REPO = REPO
        self.rid = _paper_run(self.url)
        self.busy = _start_trainings(self.url, trainings) if trainings else []
        self.driver = new_driver(root / "profile")
        self.driver.set_page_load_timeout(300)  # a first visit on a machine at full load
        stack.callback(self.driver.quit)
        stack.callback(self.resume)
        self.driver.execute_cdp_cmd("Page.addScriptToEvaluateOnNewDocument", {"source": DRAW_TIMES})
        self.visits: list[dict[str, Any]] = []
        self.navigations: list[dict[str, Any]] = []
        self.load_averages: list[float] = []

    def _workers(self) -> list[int]:
        pids = []
        for job in self.busy:
            ref = httpx.get(f"{self.url}/api/runs/{job}", timeout=30).json().get("worker_ref")
            if ref and ref.startswith("pid:"):
                pids.append(int(ref.split(":")[1]))
        return pids

    def pause(self) -> None:
        """Freezes this side's trainings while the other side is measured."""
        for pid in self._workers():
            with contextlib.suppress(OSError):
                os.killpg(pid, signal.SIGSTOP)

    def resume(self) -> None:
        for pid in self._workers():
            with contextlib.suppress(OSError):
                os.killpg(pid, signal.SIGCONT)
        if self.busy:
            time.sleep(2)  # the trainings are back on the cores before a load starts

    def visit(self, record: bool) -> None:
        """The run page in a fresh document (a repeat visit once the cache is filled)."""
        from chromium import LOAD_FIGURES

        d = self.driver
        d.get("about:blank")
        self.load_averages.append(os.getloadavg()[0])
        d.get(f"{self.url}/#/runs/{self.rid}")
        _wait_charts(d)
        time.sleep(0.3)  # requests after the last chart (a redundant redraw) count too
        if not record:
            return
        figures = d.execute_script(LOAD_FIGURES)
        figures["first_chart_ms"] = round(
            d.execute_script("return Math.min(...Object.values(window.__drawn).map(d => d.t))")
        )
        revalidated = d.execute_script(REVALIDATED)
        figures["revalidated"] = len(revalidated)
        figures["revalidated_files"] = revalidated
        figures["not_immutable"] = self.not_immutable(d.execute_script(STATIC_FILES))
        self.visits.append(figures)

    def not_immutable(self, files: list[str]) -> int:
        """Files of the page a later visit would revalidate (no long-lived Cache-Control): the
        browser's heuristic freshness spares them for a while after a checkout only."""
        count = 0
        for path in files:
            cc = httpx.get(f"{self.url}{path}", timeout=30).headers.get("cache-control", "")
            count += "immutable" not in cc and "max-age=86400" not in cc
        return count

    def navigate(self) -> None:
        """From the runs page to the run page (a click: the same document)."""
        d = self.driver
        d.get("about:blank")
        d.get(f"{self.url}/#/runs")
        deadline = time.monotonic() + 60
        link = "return document.querySelector(`a[href='#/runs/${arguments[0]}']`) !== null"
        while not d.execute_script(link, self.rid):
            if time.monotonic() > deadline:
                raise SystemExit("the runs page did not list the run")
            time.sleep(0.05)
        time.sleep(0.5)
        self.load_averages.append(os.getloadavg()[0])
        t0 = d.execute_script(
            "window.__drawn = {}; const t = performance.now();"
            " location.hash = `#/runs/${arguments[0]}`; return t",
            self.rid,
        )
        _wait_charts(d)
        drawn = d.execute_script("return Object.values(window.__drawn)")
        height = d.execute_script("return window.innerHeight")
        first = [x["t"] for x in drawn if x["top"] < height] or [x["t"] for x in drawn]
        self.navigations.append(
            {
                "nav_first_chart_ms": round(min(x["t"] for x in drawn) - t0),
                "nav_first_view_ms": round(max(first) - t0),
            }
        )

    def result(self) -> dict[str, Any]:
        out: dict[str, Any] = {"repo": str(self.repo), "loads": self.visits}
        out["navigations"] = self.navigations
        out["load_average"] = statistics.median(self.load_averages)
        keys = [k for k, v in self.visits[0].items() if type(v) in (int, float)]
        median = {k: statistics.median(r[k] for r in self.visits) for k in keys}
        for k in self.navigations[0]:
            median[k] = statistics.median(n[k] for n in self.navigations)
        out["median"] = median
        out["revalidated_files"] = self.visits[-1]["revalidated_files"]
        return out


def measure(repos: dict[str, Path], loads: int, trainings: int) -> dict[str, Any]:
    """Every side's loads interleaved (one load of each in turn: the machine's other work
    weighs on both alike); with trainings, only the measured side's trainings run."""
    # Paused trainings send no heartbeats: their servers must not take them for dead.
    os.environ["ILPO_STUDIO_HEARTBEAT_TIMEOUT"] = "3600"
    with contextlib.ExitStack() as stack:
        sides = [Side(name, repo, stack, trainings) for name, repo in repos.items()]

        def each(fn: Any) -> None:
            for side in sides:
                for other in sides:
                    if other is not side:
                        other.pause()
                side.resume()
                fn(side)

        each(lambda s: s.visit(record=False))  # a first visit: the cache fills
        for _ in range(loads):
            each(lambda s: s.visit(record=True))
            each(lambda s: s.navigate())
        for side in sides:
            side.resume()
            for job in side.busy:
                httpx.post(f"{side.url}/api/runs/{job}/cancel", timeout=30)
        return {side.name: side.result() for side in sides}


SHOWN = ["first_chart_ms", "first_view_ms", "all_charts_ms", "dom_content_loaded_ms",
         "nav_first_chart_ms", "nav_first_view_ms", "revalidated", "not_immutable",
         "api_requests"]  # fmt: skip


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--loads", type=int, default=5)
    ap.add_argument("--baseline", type=Path, help="another checkout, measured in the same run")
    ap.add_argument("--trainings", type=int, default=0, help="real trainings during the loads")
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    repos = {"baseline": args.baseline.resolve()} if args.baseline else {}
    repos["this"] = REPO
    results: dict[str, Any] = {"trainings": args.trainings}
    results.update(measure(repos, args.loads, args.trainings))
    print(f"{args.trainings} trainings during the loads, {args.loads} loads each")
    for name in ("baseline", "this"):
        if name in results:
            r = results[name]
            shown = {k: r["median"].get(k) for k in SHOWN}
            print(f"{name:9s} {r['repo']} (load {r['load_average']:.1f}): {json.dumps(shown)}")
    if args.baseline:
        for k in SHOWN[:6]:
            a, b = results["baseline"]["median"][k], results["this"]["median"][k]
            print(f"{k}: {a:.0f} -> {b:.0f} ms ({a / max(b, 1):.2f}x faster)")
        a, b = (
            results["baseline"]["median"]["revalidated"],
            results["this"]["median"]["revalidated"],
        )
        print(f"revalidated on a repeat visit: {a:.0f} -> {b:.0f} files")
        a, b = (results[n]["median"]["not_immutable"] for n in ("baseline", "this"))
        print(f"files without long-lived caching (revalidated once stale): {a:.0f} -> {b:.0f}")
    if args.json:
        args.json.write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

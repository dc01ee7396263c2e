"""Load time of the run page of a finished paper-sized run (headless Chromium, warm cache).

    python bench/bench_run_page_load.py                          # this checkout, 5 loads
    python bench/bench_run_page_load.py --baseline /tmp/old      # and another checkout
    python bench/bench_run_page_load.py --loads 9 --json out.json

Starts ``ilpo serve`` from each checkout on a fresh data dir, writes the paper-sized external
run of the browser test (20 series of 6,000 points, through the ingest API), opens its page
once to warm the cache (plotly.min.js is cached for a day, as for a returning user), then
``--loads`` times in a fresh document. Each load records, from the document's first script
on, when every chart first holds points (tests/chromium.py ``DRAW_TIMES``) and prints the
medians: ``first_view_ms`` (every chart on the first screen drawn), ``all_charts_ms`` (the
last chart drawn), Navigation Timing's DOMContentLoaded and load events, and the metrics
reads. Target (issue 10): first view <= 1,000 ms on an idle machine. The ratio is against
``--baseline`` measured in the same run.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))

CHARTS = ["unique", "return", "usage", "entropy", "latent-loss", "pretrain-loss", "remap-loss",
          "zstar"]  # fmt: skip


def measure(repo: Path, loads: int) -> dict[str, Any]:
    from chromium import DRAW_TIMES, LOAD_FIGURES, new_driver
    from test_browser import _serve
    from test_browser_dashboard import _paper_run

    root = Path(tempfile.mkdtemp(prefix="bench-run-page-"))
    old = os.environ.get("PYTHONPATH")
    os.environ["PYTHONPATH"] = str(repo)
    import test_browser

    test_browser.REPO = repo  # _serve starts the server from this checkout
    driver = new_driver(root / "profile")
    try:
        with _serve(root) as url:
            rid = _paper_run(url)
            driver.execute_cdp_cmd("Page.addScriptToEvaluateOnNewDocument", {"source": DRAW_TIMES})
            runs = []
            for i in range(loads + 1):
                driver.get("about:blank")
                driver.get(f"{url}/#/runs/{rid}")
                deadline = time.monotonic() + 60
                while True:
                    drawn = driver.execute_script("return Object.keys(window.__drawn || {})")
                    if all(c in drawn for c in CHARTS):
                        break
                    if time.monotonic() > deadline:
                        raise SystemExit(f"not every chart drew: {drawn}")
                    time.sleep(0.05)
                time.sleep(0.3)  # requests after the last chart (a redundant redraw) count too
                if i:  # the first load warms the cache
                    runs.append(driver.execute_script(LOAD_FIGURES))
    finally:
        driver.quit()
        test_browser.REPO = REPO
        if old is None:
            os.environ.pop("PYTHONPATH", None)
        else:
            os.environ["PYTHONPATH"] = old
    keys = [k for k, v in runs[0].items() if type(v) in (int, float)]
    out: dict[str, Any] = {"repo": str(repo), "loads": runs}
    out["median"] = {k: statistics.median(r[k] for r in runs) for k in keys}
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--loads", type=int, default=5)
    ap.add_argument("--baseline", type=Path, help="another checkout, measured in the same run")
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    results = {"load_average": os.getloadavg()}
    results["this"] = measure(REPO, args.loads)
    if args.baseline:
        results["baseline"] = measure(args.baseline.resolve(), args.loads)
    for name in ("baseline", "this"):
        if name in results:
            print(f"{name:9s} {results[name]['repo']}: {json.dumps(results[name]['median'])}")
    if args.baseline:
        for k in ("first_view_ms", "all_charts_ms"):
            a, b = results["baseline"]["median"][k], results["this"]["median"][k]
            print(f"{k}: {a:.0f} -> {b:.0f} ms ({a / max(b, 1):.2f}x faster)")
    print(f"load average {results['load_average']}")
    if args.json:
        args.json.write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

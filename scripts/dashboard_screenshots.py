"""Screenshots of the run, analysis, compare, sweep and paper pages at 1,400 and 390 px.

    python scripts/dashboard_screenshots.py [--out artifacts/screenshots/issue29]

Starts ``ilpo serve`` from this checkout on a fresh data dir (tests/test_browser.py
``_serve``), writes two paper-sized external runs through the ingest API (the browser test's
``_paper_run``), a tiny CartPole analysis and a tiny sweep (seconds of real training each),
then saves each page's full length, as headless Chromium draws it, as ``<page>-<width>.png``.
Also prints, per page and width, how far the page is wider than the window (0: no overflow).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import httpx

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))
# the tests' Page.shot saves only when asked (the suite does not, by default)
os.environ["ILPO_TEST_SCREENSHOTS"] = "1"

SWEEP = {
    "env": "CartPole-v1", "methods": ["ilpo", "ilpo-mp"], "experts": ["deterministic"],
    "seeds": 2, "remaps": 1,
    "run": {"dataset_size": 300, "pretrain": {"epochs": 1}, "latent": {"epochs": 2},
            "remap": {"steps": 60, "eval_every": 30, "final_episodes": 1}, "log_every": 5},
}  # fmt: skip
RECORDING = {"env": "CartPole-v1", "expert": "deterministic", "size": 600, "seed": 0}


def wait(what: str, fn: Any, timeout: float = 600, every: float = 1.0) -> Any:
    deadline = time.monotonic() + timeout
    while True:
        value = fn()
        if value:
            return value
        if time.monotonic() > deadline:
            raise SystemExit(f"timed out waiting for {what}")
        time.sleep(every)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, default=REPO / "artifacts" / "screenshots" / "issue29")
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    from chromium import new_driver
    from test_browser import Page, _serve
    from test_browser_dashboard import _paper_run

    root = Path(tempfile.mkdtemp(prefix="dash-shots-"))
    driver = new_driver(root / "profile")
    driver.set_page_load_timeout(300)
    try:
        with _serve(root) as url:
            api = httpx.Client(base_url=url, timeout=60)
            runs = [_paper_run(url), _paper_run(url)]
            analysis = api.post("/api/analyses", json={"recording": RECORDING}).json()["id"]
            sweep = api.post("/api/sweeps", json=SWEEP).json()["id"]
            wait("the analysis", lambda: api.get(f"/api/analyses/{analysis}").json()["status"]
                 in ("succeeded", "failed"))  # fmt: skip
            wait("a sweep member to finish", lambda: any(
                m.get("status") == "succeeded"
                for m in api.get("/api/runs", params={"limit": 50}).json()["items"]
                if m["id"] not in runs
            ), timeout=900)  # fmt: skip
            pages = {
                "run": f"#/runs/{runs[0]}",
                "analysis": f"#/analyses/{analysis}",
                "compare": f"#/compare?ids={runs[0]},{runs[1]}",
                "sweep": f"#/sweeps/{sweep}",
                "paper": "#/paper",
                "runs": "#/runs",
            }
            p = Page(driver, url)
            for width in (1400, 390):
                driver.set_window_size(width, 900)
                for name, hash_ in pages.items():
                    driver.get("about:blank")
                    driver.get(f"{url}/{hash_}")
                    time.sleep(6)  # charts drawn (the draw queue: one per task)
                    overflow = driver.execute_script(
                        "return document.documentElement.scrollWidth - window.innerWidth"
                    )
                    p.shot(f"{name}-{width}")
                    shot = SHOTS_DIR() / f"{name}-{width}.png"
                    shot.replace(args.out / shot.name)
                    print(
                        f"{name:9s} {width:5d} px: overflow {overflow} px -> {args.out / shot.name}"
                    )
    finally:
        driver.quit()
    return 0


def SHOTS_DIR() -> Path:  # where Page.shot writes
    from test_browser import SHOTS

    return SHOTS


if __name__ == "__main__":
    raise SystemExit(main())

"""Requests per minute the dashboard makes while several runs train (headless Chromium).

    python bench/bench_dashboard_requests.py                       # 8 live runs, 60 s a page
    python bench/bench_dashboard_requests.py --runs 20 --seconds 30
    python bench/bench_dashboard_requests.py --repo /tmp/old-checkout   # another version

Starts ``ilpo serve --access-log`` from ``--repo`` with the fake pipeline of the tests (no
torch; ``--runs`` runs that each log a point and a progress report every 20 ms, batched by
the workers' sink) plus one external run this script drives (progress, a collapse event and
``latent/collapsed`` points), opens ``#/runs`` and then ``#/compare?ids=<all of them>`` in
headless Chromium and counts the browser's requests in the server's access log (the workers'
``/api/ingest`` posts excluded), per endpoint. Also checks that the pages stay live: the
runs' progress texts change, the external run's row says "collapsing", Compare's
unique-latent curves gain points; then drops each page's stream and counts what the
reconnect reads.
"""

from __future__ import annotations

import argparse
import collections
import contextlib
import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import httpx

REPO = Path(__file__).resolve().parents[1]
CHROMIUM = "/usr/bin/chromium"
CHROMEDRIVER = "/usr/bin/chromedriver"
ACCESS = re.compile(r'"(GET|POST|DELETE) (\S+) HTTP/[\d.]+" (\d+)')


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def endpoint(path: str) -> str:
    path = path.split("?", 1)[0]
    return re.sub(r"/\d+(?=/|$)", "/{id}", path)


def count(log: Path, start: int) -> tuple[collections.Counter[str], int]:
    text = log.read_bytes()[start:].decode(errors="replace")
    found: collections.Counter[str] = collections.Counter()
    for m in ACCESS.finditer(text):
        if "/api/ingest/" not in m.group(2):
            found[f"{m.group(1)} {endpoint(m.group(2))}"] += 1
    return found, len(text.encode())


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repo", type=Path, default=REPO, help="the checkout to serve")
    ap.add_argument("--runs", type=int, default=8, help="live runs (fake pipeline)")
    ap.add_argument("--seconds", type=float, default=60.0, help="measurement per page")
    ap.add_argument("--json", type=Path, help="write the results here")
    ap.add_argument("--keep", action="store_true", help="keep the server's log and database")
    args = ap.parse_args()

    root = Path(tempfile.mkdtemp(prefix="bench-dashboard-"))
    port = free_port()
    url = f"http://127.0.0.1:{port}"
    log = root / "server.log"
    env = dict(os.environ)
    env.pop("ILPO_STUDIO_TOKEN", None)
    env.update(
        PYTHONPATH=os.pathsep.join([str(args.repo), str(args.repo / "tests")]),
        ILPO_STUDIO_PIPELINE="app_fake_pipeline:fake_pipeline",
        FAKE_STEP_SLEEP="0.02",
    )
    cmd = [
        sys.executable, "-m", "app.cli", "serve", "--port", str(port),
        "--data-dir", str(root / "data"), "--database-url", f"sqlite:///{root / 'studio.db'}",
        "--max-workers", str(args.runs), "--log-level", "info", "--access-log",
    ]  # fmt: skip
    with open(log, "wb") as fh:
        server = subprocess.Popen(
            cmd, cwd=args.repo, env=env, stdout=fh, stderr=subprocess.STDOUT,
            start_new_session=True,
        )  # fmt: skip
    http = httpx.Client(base_url=url, timeout=10)
    driver = None
    stop = threading.Event()
    results: dict[str, Any] = {"repo": str(args.repo), "live_runs": args.runs + 1}
    try:
        deadline = time.monotonic() + 30
        while True:
            with contextlib.suppress(httpx.HTTPError):
                if http.get("/api/health").status_code == 200:
                    break
            if server.poll() is not None or time.monotonic() > deadline:
                raise SystemExit(f"the server did not start:\n{log.read_text()[-3000:]}")
            time.sleep(0.1)
        steps = int((2 * args.seconds + 60) / 0.02)  # outlasts both measurements
        ids = []
        for seed in range(args.runs):
            body = {"env": "CartPole-v1", "method": "ilpo-mp", "seed": seed,
                    "remap": {"steps": steps}}  # fmt: skip
            ids.append(http.post("/api/runs", json=body).json()["id"])
        ext = http.post("/api/runs/external", json={"name": "driven by the bench"}).json()
        ext_id, token = ext["run"]["id"], ext["ingest_token"]
        ids.append(ext_id)

        def drive() -> None:  # the external run: progress 5/s, collapsed after 5 s
            auth = {"Authorization": f"Bearer {token}"}
            step, t0 = 0, time.monotonic()
            collapsed = False
            while not stop.is_set():
                step += 10
                now_collapsed = time.monotonic() - t0 > 5
                body: dict[str, Any] = {
                    "points": [{"step": step, "metrics": {
                        "latent/unique_latents": 1.0 if now_collapsed else 3.0,
                        "latent/collapsed": float(now_collapsed)}}],
                    "progress": {"phase": "latent", "step": step, "total": 10**6},
                }  # fmt: skip
                if now_collapsed and not collapsed:
                    body["events"] = [{"kind": "collapse", "message": "bench collapse"}]
                    collapsed = True
                with contextlib.suppress(httpx.HTTPError):
                    http.post(f"/api/ingest/{ext_id}", json=body, headers=auth)
                stop.wait(0.2)

        driver_thread = threading.Thread(target=drive, daemon=True)
        driver_thread.start()
        deadline = time.monotonic() + 60
        while True:
            items = http.get("/api/runs", params={"status": "running", "limit": 500}).json()
            if items["total"] >= len(ids):
                break
            if time.monotonic() > deadline:
                raise SystemExit(f"only {items['total']} of {len(ids)} runs started")
            time.sleep(0.2)

        from selenium import webdriver
        from selenium.webdriver.chrome.options import Options
        from selenium.webdriver.chrome.service import Service

        options = Options()
        options.binary_location = CHROMIUM
        for arg in ("--no-sandbox", "--disable-gpu", "--headless=new", "--window-size=1280,900",
                    "--disable-dev-shm-usage", f"--user-data-dir={root / 'profile'}"):  # fmt: skip
            options.add_argument(arg)
        options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
        driver = webdriver.Chrome(service=Service(CHROMEDRIVER), options=options)
        js = driver.execute_script

        def progress_texts() -> dict[str, str]:
            return js("""const o = {};
                for (const r of document.querySelectorAll('tr[data-run-id]'))
                  o[r.dataset.runId] = r.querySelector('.phase-name').textContent
                    + ' | ' + r.children[10].textContent;
                return o;""")

        pages = {
            "runs": f"{url}/#/runs",
            "compare": f"{url}/#/compare?ids={','.join(map(str, ids))}",
        }
        for name, address in pages.items():
            driver.get(address)
            time.sleep(3)  # the page's own loading, not counted
            _, offset = count(log, 0)
            before = progress_texts() if name == "runs" else None
            points0 = js("return [...document.querySelectorAll('[data-chart=cmp-unique]')]"
                         ".map(e => +e.dataset.points)[0] || 0")  # fmt: skip
            time.sleep(args.seconds)
            found, _ = count(log, offset)
            total = sum(found.values())
            entry: dict[str, Any] = {
                "seconds": args.seconds,
                "requests": total,
                "per_minute": round(total * 60 / args.seconds, 1),
                "by_endpoint": dict(found.most_common()),
            }
            if name == "runs":
                after = progress_texts()
                entry["rows_changed"] = sum(1 for k, v in after.items() if before.get(k) != v)
                entry["external_row"] = after.get(str(ext_id))
            else:
                entry["unique_points"] = [
                    points0,
                    js("return [...document.querySelectorAll('[data-chart=cmp-unique]')]"
                       ".map(e => +e.dataset.points)[0] || 0"),
                ]  # fmt: skip
            # a lost connection: the page reconnects (backoff from 1 s) and reads what it missed
            _, offset = count(log, 0)
            dropped = js("return window.__studio.page.stream.drop()")
            time.sleep(6)
            found, _ = count(log, offset)
            entry["after_a_dropped_stream"] = {
                "dropped": dropped,
                "connects": js("return window.__studio.page.stream.connects"),
                "state": js("return window.__studio.page.stream.state"),
                "requests_in_6_s": dict(found.most_common()),
            }
            entry["console_errors"] = [
                e["message"] for e in driver.get_log("browser") if e["level"] == "SEVERE"
            ]
            results[name] = entry
        print(json.dumps(results, indent=1))
        if args.json:
            args.json.write_text(json.dumps(results, indent=1))
        return 0
    finally:
        stop.set()
        if driver is not None:
            driver.quit()
        with contextlib.suppress(httpx.HTTPError, ValueError, KeyError):
            for run in http.get("/api/runs", params={"status": "running", "limit": 500}).json()[
                "items"
            ]:
                ref = run.get("worker_ref") or ""
                if ref.startswith("pid:"):
                    with contextlib.suppress(OSError):
                        os.killpg(int(ref.split(":")[1]), signal.SIGKILL)
        server.send_signal(signal.SIGTERM)
        try:
            server.wait(15)
        except subprocess.TimeoutExpired:
            os.killpg(server.pid, signal.SIGKILL)
        http.close()
        if args.keep:
            print(f"server log: {log}", file=sys.stderr)
        else:
            shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())

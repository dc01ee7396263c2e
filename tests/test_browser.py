"""The dashboard in a real headless Chromium against a real ``ilpo serve``.

Starts the server (its own data directory and SQLite database, the real pipeline), drives
Debian's ``chromium`` through ``chromedriver`` with Selenium and walks the researcher's path:
the runs page, the New-run form (a server 422 shown next to its field, then a tiny CartPole
ILPO-MP run), the run page while it trains (charts gain points over SSE, a dropped stream
reconnects and resumes without gaps or duplicates, status reaches ``succeeded``), the analysis
of the dataset the run recorded from the shipped expert (the Fig. 7 selection curve and the
chosen k), and the comparison of two seeds. Screenshots go to ``artifacts/screenshots/``.

The browser comes from ``scripts/install-browser.sh`` (run by ``scripts/test.sh``; this test
runs it too when chromium or chromedriver is missing).
"""

from __future__ import annotations

import contextlib
import itertools
import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
from app_fixtures import kill_pids, workers_of
from chromium import HEIGHT, WIDTH

REPO = Path(__file__).resolve().parents[1]
SHOTS = REPO / "artifacts" / "screenshots"
SCREENSHOTS = os.environ.get("ILPO_TEST_SCREENSHOTS", "") not in ("", "0")
"""Whether the tests save their pages' screenshots (``ILPO_TEST_SCREENSHOTS=1``): about a
second each on a busy machine, and nobody looks at them in CI. A failure's is always saved."""

pytestmark = [pytest.mark.browser, pytest.mark.timeout(240)]

# A tiny CartPole ILPO-MP run: seconds of training, every phase and every chart exercised,
# long enough (even on a loaded 2-core machine) for points to arrive while it is running.
TINY = {
    "dataset_size": "600",
    "pretrain.epochs": "2",
    "latent.epochs": "4",
    "remap.steps": "150",
    "remap.eval_every": "30",
    "remap.final_episodes": "1",
    "log_every": "5",
}


# ----------------------------------------------------------------------------- fixtures


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@contextlib.contextmanager
def _serve(
    root: Path,
    token: str | None = None,
    env_extra: dict[str, str] | None = None,
    max_workers: int = 2,
) -> Iterator[str]:
    """``python -m app.cli serve`` (uvicorn) on a free loopback port, fresh data dir and DB;
    ``env_extra`` adds server settings (tests/ is importable, e.g. for a test pipeline)."""
    data = root / "data"
    port = _free_port()
    url = f"http://127.0.0.1:{port}"
    env = dict(os.environ)
    env.pop("ILPO_STUDIO_TOKEN", None)
    if token:
        env["ILPO_STUDIO_TOKEN"] = token
    env["ILPO_DATA_DIR"] = str(data)
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), str(REPO / "tests")])
    env.update(env_extra or {})
    log_path = root / "server.log"
    args = [
        sys.executable, "-m", "app.cli", "serve", "--port", str(port), "--data-dir", str(data),
        "--database-url", f"sqlite:///{root / 'studio.db'}", "--max-workers", str(max_workers),
        "--log-level", "warning",
    ]  # fmt: skip
    with open(log_path, "wb") as log:
        proc = subprocess.Popen(
            args, cwd=REPO, env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True
        )
    try:
        deadline = time.monotonic() + 30
        while True:
            if proc.poll() is not None:
                pytest.fail(f"the server exited with {proc.returncode}:\n{log_path.read_text()}")
            with contextlib.suppress(httpx.HTTPError):
                if httpx.get(f"{url}/api/health", timeout=2).status_code == 200:
                    break
            if time.monotonic() > deadline:
                pytest.fail(f"the server was not healthy in 30 s:\n{log_path.read_text()}")
            time.sleep(0.1)
        yield url
    finally:
        # local workers outlive the server by design (adoption on restart): every one of its
        # data directory goes, before the stop and again after (one started while stopping)
        kill_pids(workers_of(data))
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(15)
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(5)
        kill_pids(workers_of(data))
        if SHOTS.is_dir():  # kept with the screenshots: what the server said during the test
            shutil.copy(log_path, SHOTS / f"server{'-token' if token else ''}.log")


@pytest.fixture(scope="module")
def hold(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Created by the test once the page has drawn the live run's points: until then the
    module's runs wait at the start of remapping (tests/gated_pipeline.py), so a fast run on
    a busy machine cannot end before the page has shown it training."""
    return tmp_path_factory.mktemp("hold") / "open"


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory, hold: Path) -> Iterator[str]:
    from gated_pipeline import hold_env

    env = {"ILPO_STUDIO_PIPELINE": "gated_pipeline:gated_pipeline", **hold_env(hold, "remap")}
    try:
        with _serve(tmp_path_factory.mktemp("dashboard"), env_extra=env) as url:
            yield url
    finally:
        hold.touch()  # a failed test must not leave a held worker waiting


# ----------------------------------------------------------------------------- helpers


class Page:
    """Small helpers over the driver: waits, JS reads, screenshots, console errors."""

    def __init__(self, driver: Any, url: str) -> None:
        from selenium.webdriver.common.by import By

        self.d = driver
        self.url = url
        self.By = By
        self.console: list[dict[str, Any]] = []
        SHOTS.mkdir(parents=True, exist_ok=True)

    def js(self, script: str, *args: Any) -> Any:
        return self.d.execute_script(script, *args)

    def wait(
        self, predicate: Callable[[], Any], timeout: float, what: str, interval: float = 0.1
    ) -> Any:
        deadline = time.monotonic() + timeout
        last_error: Exception | None = None
        while time.monotonic() < deadline:
            try:
                value = predicate()
                if value:
                    return value
            except Exception as exc:  # stale elements while the page re-renders
                last_error = exc
            time.sleep(interval)
        self.shot("failure")
        pytest.fail(
            f"timed out after {timeout} s waiting for {what} (last error: {last_error}); "
            f"console: {self.read_console()[-10:]}"
        )

    def find(self, css: str) -> Any:
        return self.d.find_element(self.By.CSS_SELECTOR, css)

    def finds(self, css: str) -> list[Any]:
        return self.d.find_elements(self.By.CSS_SELECTOR, css)

    def by_id(self, element_id: str) -> Any:
        return self.d.find_element(self.By.ID, element_id)

    def click(self, css: str) -> None:
        """Finds and clicks, again if the live page re-rendered the element in between."""
        from selenium.common.exceptions import StaleElementReferenceException

        for attempt in range(5):
            el = self.wait(lambda: self.find(css), 10, css)
            try:
                self.js("arguments[0].scrollIntoView({block: 'center'})", el)
                el.click()
                return
            except StaleElementReferenceException:
                if attempt == 4:
                    raise
                time.sleep(0.1)

    def row_text(self, css: str) -> str:
        """Text of the first element matching css, read atomically (rows re-render live)."""
        return str(
            self.js(
                "const e = document.querySelector(arguments[0]); return e ? e.textContent : ''", css
            )
        )

    def set_input(self, element_id: str, value: str) -> None:
        el = self.by_id(element_id)
        self.js("arguments[0].scrollIntoView({block: 'center'})", el)
        el.clear()
        el.send_keys(value)

    def select(self, element_id: str, value: str) -> None:
        from selenium.webdriver.support.ui import Select

        Select(self.by_id(element_id)).select_by_value(value)

    def hash(self) -> str:
        return str(self.js("return location.hash"))

    def points(self, chart: str) -> int:
        return int(
            self.js(
                "const e = document.querySelector(`[data-chart='${arguments[0]}']`);"
                " return e ? Number(e.dataset.points || 0) : -1",
                chart,
            )
        )

    def shot(self, name: str, full: bool = True) -> Path:
        """A PNG of the viewport, or of the whole page (up to 7,000 px) captured beyond the
        viewport: no window resize, so no chart redraws at another size and no wait. Only
        with ``SCREENSHOTS`` on, or for a failure."""
        path = SHOTS / f"{name}.png"
        if not SCREENSHOTS and name != "failure":
            return path
        if not full:
            self.d.save_screenshot(str(path))
            return path
        import base64

        size = self.d.execute_cdp_cmd("Page.getLayoutMetrics", {})["cssContentSize"]
        clip = {"x": 0, "y": 0, "width": size["width"], "height": min(size["height"], 7000)}
        shot = self.d.execute_cdp_cmd(
            "Page.captureScreenshot",
            {"format": "png", "captureBeyondViewport": True, "clip": {**clip, "scale": 1}},
        )
        path.write_bytes(base64.b64decode(shot["data"]))
        return path

    def read_console(self) -> list[dict[str, Any]]:
        with contextlib.suppress(Exception):
            self.console.extend(self.d.get_log("browser"))
        return self.console


def _severe(entries: list[dict[str, Any]]) -> list[str]:
    """Console errors, less the network line Chromium logs for the 422 the test provokes."""
    return [
        e["message"]
        for e in entries
        if e.get("level") == "SEVERE" and "status of 422" not in e["message"]
    ]


# ----------------------------------------------------------------------------- the test


def test_dashboard_trains_watches_analyses_and_compares(
    server: str, browser: Any, hold: Path
) -> None:
    t_start = time.monotonic()
    p = Page(browser, server)
    api = httpx.Client(base_url=server, timeout=10)

    # -- 1. the runs page of an empty studio --------------------------------------------
    browser.get(f"{server}/#/runs")
    p.wait(
        lambda: p.js(
            "return !!window.Plotly && !!document.querySelector('.empty-state:not([hidden])')"
        ),
        20,
        "the runs page (empty state) with plotly loaded from /vendor",
    )
    assert p.js("return document.querySelector('.mainnav a.active').dataset.nav") == "runs"
    p.wait(lambda: "running" in p.find("#health").text, 10, "the health indicator")
    p.shot("01-runs-empty")

    # -- 2. the New-run form: schema-built, a 422 next to its field, then a tiny run -----
    p.click('.mainnav a[data-nav="new"]')
    p.wait(
        lambda: p.finds("#run-form [data-field='remap.steps']"),
        20,
        "the form built from the schema",
    )
    envs = [o.get_attribute("value") for o in p.finds("#f-env option")]
    assert "CartPole-v1" in envs and len(envs) >= 5, envs
    p.select("f-env", "CartPole-v1")
    p.click('.radio-card[data-value="ilpo-mp"]')
    p.click('input[name="expert"][value="deterministic"]')
    p.set_input("f-seed", "0")
    p.click("details.advanced > summary")
    for field, value in TINY.items():
        p.set_input(f"f-{field}", value)
    # the paper's default is shown next to the budget, the changed value is highlighted
    remap = p.find("[data-field='remap.steps']")
    assert "default 1000" in remap.text and "changed" in (remap.get_attribute("class") or "")

    # |Z| = 1 cannot be remapped: the server's 422 appears next to the |Z| field
    p.select("f-latents-mode", "custom")
    p.set_input("f-latents-n", "1")
    p.click('[data-action="submit-run"]')
    err = p.wait(
        lambda: p.find('[data-error-for="latents"]').text, 10, "the 422 message next to |Z|"
    )
    assert "between 2 and 256" in err, err
    assert p.hash().startswith("#/new")
    assert "has-error" in (p.find("[data-field='latents']").get_attribute("class") or "")
    p.shot("02-new-run-422")

    p.select("f-latents-mode", "default")
    p.click('[data-action="submit-run"]')
    run_hash = p.wait(
        lambda: re.fullmatch(r"#/runs/(\d+)", p.hash()), 15, "the run page after submitting"
    )
    run_id = int(run_hash.group(1))
    config = api.get(f"/api/runs/{run_id}").json()["config"]
    assert (
        config["method"] == "ilpo-mp"
        and config["remap"]["steps"] == 150
        and config["dataset_size"] == 600
    )
    assert config["latents"] is None and config["log_every"] == 5

    # -- 3. the run page while it trains -------------------------------------------------
    charts = [
        "unique",
        "return",
        "usage",
        "latent-loss",
        "pretrain-loss",
        "remap-loss",
        "zstar",
        "entropy",
    ]
    samples: list[tuple[float, str, int]] = []
    # the page samples itself every 100 ms too: on a loaded machine one round trip of the
    # driver can take longer than the whole latent phase of this tiny run
    p.js("""
        window.__pointSamples = [];
        window.__pointSampler = setInterval(() => {
          const b = document.querySelector('.badge-slot .badge');
          const pts = [...document.querySelectorAll('.run-page [data-chart]')]
            .reduce((a, e) => a + Number(e.dataset.points || 0), 0);
          window.__pointSamples.push([b ? b.dataset.status : '', pts]);
        }, 100);""")
    live_shot = False
    dropped = None
    first_points: float | None = None
    deadline = time.monotonic() + 150
    while True:
        state = p.js("""
            const b = document.querySelector('.badge-slot .badge');
            const pts = [...document.querySelectorAll('.run-page [data-chart]')]
              .reduce((a, e) => a + Number(e.dataset.points || 0), 0);
            return [b ? b.dataset.status : '', pts];""")
        status, total = state[0], int(state[1])
        samples.append((time.monotonic(), status, total))
        if status == "running" and total > 0 and dropped is None:
            # a lost connection: the page must reconnect and resume after its last points
            dropped = bool(p.js("return window.__studio.page.stream.drop()"))
            first_points = time.monotonic()
            if not live_shot:
                p.shot("03-run-training", full=False)
                live_shot = True
        if not hold.exists() and first_points is not None:
            # remapping may start once the charts grew while the run trained (or, if the page
            # opened after the held run's last points, 2 s later: remapping's points grow them)
            running = [t for _, s, t in samples if s == "running"]
            grew = any(b > a for a, b in itertools.pairwise(running))
            if grew or time.monotonic() - first_points > 2:
                hold.touch()
        if status in ("failed", "crashed", "cancelled"):
            p.shot("failure")
            pytest.fail(
                f"run {run_id} {status}: {api.get(f'/api/runs/{run_id}').json().get('error')}"
            )
        if status == "succeeded" and p.points("return") >= 3 and p.row_text(".summary .big-number"):
            break
        if time.monotonic() > deadline:
            p.shot("failure")
            pytest.fail(f"run {run_id} did not succeed in time; samples {samples[-5:]}")
        time.sleep(0.12)

    live = p.js("return window.__studio.page.live")
    live_running = [e for e in live if e["status"] == "running" and e["points"] > 0]
    assert live_running, f"no points arrived over SSE while the run trained: {live}"
    in_page = p.js("clearInterval(window.__pointSampler); return window.__pointSamples")
    running = [t for _, s, t in samples if s == "running"]
    running_in_page = [int(t) for s, t in in_page if s == "running"]
    assert any(b > a for a, b in itertools.pairwise(running)) or any(
        b > a for a, b in itertools.pairwise(running_in_page)
    ), f"the charts did not gain points while the run was running: {samples}"
    assert p.js("return window.__studio.page.store.stats.reloads") == 0

    # every point exactly once (history + live + the gap filled after the dropped stream)
    server_counts = {
        i["key"]: i["count"] for i in api.get(f"/api/runs/{run_id}/metrics/keys").json()
    }

    def page_counts() -> dict[str, int]:
        return p.js(
            "const s = window.__studio.page.store;"
            " return Object.fromEntries(s.keys().map(k => [k, s.count(k)]))"
        )

    # (a gap fill after the reconnect may still be in flight when the status arrives)
    p.wait(lambda: page_counts() == server_counts, 10, f"the page to hold {server_counts}")
    if dropped:
        p.wait(
            lambda: p.js("return window.__studio.page.stream.connects") >= 2,
            15,
            "the stream to reconnect",
        )
        assert p.find(".conn").get_attribute("data-conn") in ("live", "ended")

    for chart in charts:
        assert p.points(chart) > 0, f"chart {chart} has no points"
    assert p.points("unique") >= 2 and p.points("return") >= 3
    assert p.js("return document.querySelector('.verdict').dataset.verdict") in (
        "ok",
        "warn",
        "bad",
    )
    assert "collapse" in p.row_text(".verdict").lower()
    assert p.finds(".stepper .step-done") and not p.finds(".stepper .step-current")
    p.wait(lambda: "latent_model.pt" in p.row_text(".downloads"), 10, "the weights download")
    assert p.js("return document.querySelector('#plot-return').data.length") >= 2
    shapes = p.js("return (document.querySelector('#plot-return').layout.shapes || []).length")
    assert shapes >= 2, "the expert and random reference lines are missing"
    p.shot("04-run-succeeded")

    # a second seed (submitted over REST) trains while the analysis runs, for Compare
    second = api.post("/api/runs", json={**config, "seed": 1}).json()["id"]

    # -- 4. the runs table ----------------------------------------------------------------
    p.click('.mainnav a[data-nav="runs"]')
    row = f'tr[data-run-id="{run_id}"][data-status="succeeded"]'
    text = p.wait(lambda: p.row_text(row), 10, "the run's row, succeeded")
    # env, method, the outcome and the collapse flag from the run's summary
    assert "CartPole-v1" in text and "ILPO-MP" in text
    flag = p.row_text(f'{row} td[data-col="collapse"] .flag')
    assert flag in ("no collapse", "intermittent", "recovered", "collapsed"), flag
    assert re.match(r"-?\d+\.\d\d · ", p.row_text(f'{row} td[data-col="outcome"]'))

    # -- 5. the analysis of the dataset recorded from the shipped expert -----------------
    p.click('.mainnav a[data-nav="datasets"]')
    p.wait(
        lambda: "CartPole-v1" in p.row_text("tr[data-dataset-id]"),
        15,
        "the recorded dataset",
    )
    p.shot("05-datasets")
    p.js("""[...document.querySelectorAll('tr[data-dataset-id]')]
              .find(r => r.textContent.includes('CartPole-v1'))
              .querySelector('[data-action="analyse"]').click()""")
    p.wait(lambda: re.fullmatch(r"#/analyses/\d+", p.hash()), 10, "the analysis page")
    p.wait(lambda: p.points("selection") >= 19, 90, "the cluster-count selection curve (Fig. 7)")
    chosen = int(p.js("return document.querySelector('[data-chart=selection]').dataset.chosenK"))
    assert 2 <= chosen <= 20
    traces = p.js("return document.querySelector('[data-chart=selection]').data.map(t => t.name)")
    assert "transitions vs clusters" in traces, traces
    assert (
        p.js("return (document.querySelector('[data-chart=selection]').layout.shapes || []).length")
        >= 1
    )
    assert p.find(".verdict-head").text.strip()
    # the recommendation's evidence (issue 15): chosen k, runner-up, confidence, every criterion
    evidence = p.find("[data-card='selection'] .evidence").get_attribute("textContent")
    assert f"Recommendation: k = {chosen}" in evidence and "runner-up" in evidence, evidence
    assert "confidence" in evidence and len(p.finds("tr[data-criterion]")) == 7
    # and beside Fig. 7 the measured return against k, when the studio ships it for CartPole
    from ilpo.diagnostics.return_vs_k import load_return_vs_k

    shipped = load_return_vs_k()
    cartpole = [e for e in (shipped.entries if shipped else []) if e.env == "CartPole-v1"]
    if cartpole:
        p.wait(lambda: p.points("return-vs-k") >= 2, 10, "the return-vs-k chart")
        assert "seeds" in p.find("[data-protocol]").text
    else:
        assert "No measured return-vs-k" in p.find("[data-chart='return-vs-k-missing']").text
    assert p.finds("[data-card='table1'] td[data-value]")
    assert p.points("pca-actions") > 0 and p.points("dm-transitions") > 0
    start = p.find('[data-action="start-ilpo-mp"]')
    assert f"k = {chosen}" in start.text
    p.shot("06-analysis")

    dataset_path = p.js("return window.__studio.page.datasetPath")
    assert dataset_path and dataset_path.endswith(".npz"), dataset_path

    # the button opens the New-run form, prefilled (nothing starts before "Start run")
    runs_before = api.get("/api/runs").json()["total"]
    p.click('[data-action="start-ilpo-mp"]')
    p.wait(lambda: p.hash().startswith("#/new") and p.finds("#f-latents-n"), 10, "the form")
    p.wait(
        lambda: p.by_id("f-latents-n").get_attribute("value") == str(chosen),
        10,
        "|Z| prefilled with k",
    )
    assert p.js("return document.querySelector('input[name=method]:checked').value") == "ilpo-mp"
    source = p.js("return document.querySelector('input[name=dataset-source]:checked').value")
    assert source == "file" and p.by_id("f-dataset").get_attribute("value") == dataset_path
    assert api.get("/api/runs").json()["total"] == runs_before

    # Start run in that form (no second load of the analysis page to open it again) starts
    # ILPO-MP with |Z| = k on the analysed data (then cancelled here)
    p.click('[data-action="submit-run"]')
    started = p.wait(lambda: re.fullmatch(r"#/runs/(\d+)", p.hash()), 15, "the started run")
    mp_run = api.get(f"/api/runs/{started.group(1)}").json()
    assert mp_run["method"] == "ilpo-mp" and mp_run["config"]["latents"] == chosen
    assert mp_run["config"]["dataset"].endswith(dataset_path)
    assert api.post(f"/api/runs/{mp_run['id']}/cancel").status_code == 202

    # -- 6. compare two seeds -------------------------------------------------------------
    def second_done() -> bool:
        status = api.get(f"/api/runs/{second}").json()["status"]
        assert status not in ("failed", "crashed", "cancelled"), status
        return status == "succeeded"

    p.wait(second_done, 90, f"run {second} to succeed")
    p.click('.mainnav a[data-nav="runs"]')  # the app's own route: no page load
    for rid in (run_id, second):
        # one atomic script: the table re-renders rows as statuses and progress arrive
        p.wait(
            lambda rid=rid: p.js(
                "const b = document.querySelector(arguments[0]);"
                " if (b && !b.checked) b.click(); return !!(b && b.checked);",
                f'tr[data-run-id="{rid}"][data-status="succeeded"] input[type=checkbox]',
            ),
            15,
            f"row {rid} selected",
        )
    assert "Compare 2 selected" in p.find('[data-action="compare"]').text
    p.shot("07-runs-selected", full=False)
    p.click('[data-action="compare"]')
    p.wait(lambda: p.hash().startswith("#/compare?ids="), 10, "the compare page")
    p.wait(
        lambda: (
            p.points("cmp-mean") > 0
            and p.points("cmp-seeds") > 0
            and len(p.finds(".final-table tbody tr")) == 2
        ),
        20,
        "the comparison charts",
    )
    assert "2/2" in p.row_text(".groups-table")
    names = p.js(
        "return document.querySelector('[data-chart=cmp-mean]').data.map(t => t.name || '')"
    )
    assert any("ILPO-MP" in n and "n=2" in n for n in names), names
    p.shot("08-compare")

    # -- 7. the page's pure helpers, imported as the ES modules the page uses ---------------
    browser.set_script_timeout(10)
    checks = browser.execute_async_script("""
        const done = arguments[arguments.length - 1];
        Promise.all([import('/js/newrun.js'), import('/js/compare.js'), import('/js/charts.js')])
          .then(([n, c, ch]) => {
            const agg = c.aggregate([{steps: [0, 10], values: [0, 10]},
                                     {steps: [0, 10], values: [2, 20]}]);
            let bad = 'no error';
            try { n.parseSeeds('x'); } catch (e) { bad = e.message; }
            done({seeds: n.parseSeeds('0-2, 5'), mean: agg.mean,
                  std: agg.std.map(x => +x.toFixed(3)), ema: ch.ema([4, 4, 4], 0.9), bad});
          }).catch(e => done({error: String(e)}));""")
    assert checks.get("error") is None, checks
    assert checks["seeds"] == [0, 1, 2, 5] and "not a seed" in checks["bad"]
    assert checks["mean"] == [1, 15] and checks["std"] == [1.414, 7.071]
    assert all(abs(v - 4) < 1e-9 for v in checks["ema"])  # debiased: no pull towards 0

    # -- 8. nothing went wrong in the page -------------------------------------------------
    errors = p.js("return window.__studio.errors")
    assert not errors, errors
    severe = _severe(p.read_console())
    assert not severe, severe
    (SHOTS / "browser-test.json").write_text(
        json.dumps(
            {
                "run": run_id,
                "second_run": second,
                "chosen_k": chosen,
                "seconds": round(time.monotonic() - t_start, 1),
                "live_flushes": live,
                "samples": samples[:: max(1, len(samples) // 50)],
            },
            indent=1,
        )
    )


def test_token_is_asked_once_kept_and_sent(
    browser: Any, tmp_path_factory: pytest.TempPathFactory
) -> None:
    """With ILPO_STUDIO_TOKEN set, the first mutating request (401) asks for the token; the
    page keeps it in localStorage and sends it as a Bearer token on the next POSTs."""
    root = tmp_path_factory.mktemp("token")
    # the token's round trips are what is tested: a stand-in pipeline that trains until the
    # run is cancelled (tests/app_fake_pipeline.py), in a worker that never imports torch
    env = {
        "ILPO_STUDIO_PIPELINE": "app_fake_pipeline:fake_pipeline",
        "FAKE_UNTIL": str(root / "never-released"),
        "ILPO_STUDIO_FORK_SERVER": "0",
    }
    with _serve(root, token="s3cret-token", env_extra=env) as url:
        p = Page(browser, url)
        api = httpx.Client(base_url=url, timeout=10)
        browser.get(f"{url}/#/new")
        p.wait(lambda: p.finds('[data-preset="smoke"]'), 20, "the form")
        p.click('[data-preset="smoke"]')
        assert p.by_id("f-remap.steps").get_attribute("value") == "60"
        p.click('[data-action="submit-run"]')
        p.wait(lambda: p.finds(".modal input[type=password]"), 10, "the token prompt")
        p.shot("09-token-prompt", full=False)
        p.find(".modal input").send_keys("not-the-token")
        p.click(".modal button[type=submit]")
        msg = p.wait(lambda: p.find(".form-error").text, 10, "the refused-token message")
        assert "token" in msg.lower()
        assert api.get("/api/runs").json()["total"] == 0

        p.click('[data-action="submit-run"]')  # the stored token is wrong: asked again
        prompt = p.wait(lambda: p.find(".modal").text, 10, "the second prompt")
        assert "refused" in prompt
        p.find(".modal input").send_keys("s3cret-token")
        p.click(".modal button[type=submit]")
        p.wait(lambda: re.fullmatch(r"#/runs/\d+", p.hash()), 15, "the run page")
        assert p.js("return localStorage.getItem('ilpoStudioToken')") == "s3cret-token"
        assert p.find("#token-button").is_displayed()

        # the kept token is sent without asking: cancel the run from its page (confirmed)
        p.js("window.confirm = () => true")
        p.click('[data-action="cancel"]')
        p.wait(
            lambda: p.find(".badge-slot .badge").get_attribute("data-status") == "cancelled",
            40,
            "status cancelled",
        )
        assert not p.finds(".modal")
        p.js("localStorage.removeItem('ilpoStudioToken')")


# ----------------------------------------------------------------------------- Firefox


class _BiDiFirefox:
    """Headless Firefox over WebDriver BiDi (built into Firefox; no geckodriver needed)."""

    def __init__(self, binary: str, profile: Path) -> None:
        import websocket  # websocket-client, a dependency of selenium

        port = _free_port()
        (profile / "user.js").write_text(
            'user_pref("browser.shell.checkDefaultBrowser", false);\n'
            'user_pref("datareporting.policy.dataSubmissionEnabled", false);\n'
        )
        self.proc = subprocess.Popen(
            [binary, "--headless", "--no-remote", "--profile", str(profile),
             f"--remote-debugging-port={port}"],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True,
        )  # fmt: skip
        deadline = time.monotonic() + 60
        while True:
            try:
                self.ws = websocket.create_connection(
                    f"ws://127.0.0.1:{port}/session", timeout=60, suppress_origin=True
                )
                break
            except Exception:
                if time.monotonic() > deadline or self.proc.poll() is not None:
                    self.close()
                    pytest.fail("Firefox did not open its WebDriver BiDi port")
                time.sleep(0.2)
        self.n = 0
        self.logs: list[dict[str, Any]] = []
        self.cmd("session.new", {"capabilities": {}})
        self.cmd("session.subscribe", {"events": ["log.entryAdded"]})
        self.ctx = self.cmd("browsingContext.getTree", {})["contexts"][0]["context"]
        self.cmd(
            "browsingContext.setViewport",
            {"context": self.ctx, "viewport": {"width": WIDTH, "height": HEIGHT}},
        )

    def cmd(self, method: str, params: dict[str, Any]) -> Any:
        self.n += 1
        self.ws.send(json.dumps({"id": self.n, "method": method, "params": params}))
        while True:
            msg = json.loads(self.ws.recv())
            if msg.get("type") == "event":
                if msg.get("method") == "log.entryAdded":
                    self.logs.append(msg["params"])
                continue
            if msg.get("id") == self.n:
                if msg.get("type") == "error":
                    raise RuntimeError(f"{method}: {msg.get('error')}: {msg.get('message')}")
                return msg.get("result")

    def get(self, url: str) -> None:
        self.cmd("browsingContext.navigate", {"context": self.ctx, "url": url, "wait": "complete"})

    def js(self, expression: str) -> Any:
        r = self.cmd(
            "script.evaluate",
            {"expression": expression, "target": {"context": self.ctx}, "awaitPromise": True},
        )
        if r.get("type") == "exception":
            raise RuntimeError(r["exceptionDetails"]["text"])
        return r["result"].get("value")

    def wait(self, expression: str, timeout: float, what: str) -> Any:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with contextlib.suppress(RuntimeError):
                value = self.js(expression)
                if value:
                    return value
            time.sleep(0.2)
        self.shot(SHOTS / "firefox-failure.png")
        pytest.fail(f"Firefox: timed out waiting for {what}")

    def shot(self, path: Path) -> None:
        import base64

        data = self.cmd(
            "browsingContext.captureScreenshot", {"context": self.ctx, "origin": "document"}
        )["data"]
        path.write_bytes(base64.b64decode(data))

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self.cmd("session.end", {})
        with contextlib.suppress(ProcessLookupError):
            os.killpg(self.proc.pid, signal.SIGTERM)
        with contextlib.suppress(subprocess.TimeoutExpired):
            self.proc.wait(10)


FIREFOX = shutil.which("firefox-esr") or shutil.which("firefox")


# The Chromium test's assertions again in a second engine: `-m slow` (12 s idle, 40 s loaded).
@pytest.mark.slow
@pytest.mark.skipif(
    FIREFOX is None, reason="Firefox is not installed (optional: apt-get install firefox-esr)"
)
def test_firefox_draws_the_run_and_analysis_pages(
    server: str, tmp_path_factory: pytest.TempPathFactory
) -> None:
    """The same pages in Firefox: charts drawn, no page errors (runs the Chromium test's jobs,
    or makes its own when run alone)."""
    api = httpx.Client(base_url=server, timeout=10)
    runs = api.get("/api/runs", params={"status": "succeeded"}).json()["items"]
    if not runs:
        rid = api.post(
            "/api/runs",
            json={
                "env": "CartPole-v1",
                "method": "ilpo-mp",
                "dataset_size": 300,
                "pretrain": {"epochs": 1},
                "latent": {"epochs": 1},
                "remap": {"steps": 60, "eval_every": 30, "final_episodes": 1},
            },
        ).json()["id"]
        deadline = time.monotonic() + 90
        while api.get(f"/api/runs/{rid}").json()["status"] != "succeeded":
            assert time.monotonic() < deadline, "the run did not succeed"
            time.sleep(0.3)
        runs = [api.get(f"/api/runs/{rid}").json()]
    analyses = api.get("/api/analyses", params={"status": "succeeded"}).json()["items"]
    if not analyses:
        ds = api.get("/api/datasets").json()[0]
        aid = api.post("/api/analyses", json={"dataset_id": ds["id"], "config": {}}).json()["id"]
        deadline = time.monotonic() + 90
        while api.get(f"/api/analyses/{aid}").json()["status"] != "succeeded":
            assert time.monotonic() < deadline, "the analysis did not succeed"
            time.sleep(0.3)
        analyses = [api.get(f"/api/analyses/{aid}").json()]
    SHOTS.mkdir(parents=True, exist_ok=True)
    ff = _BiDiFirefox(FIREFOX, tmp_path_factory.mktemp("firefox-profile"))
    try:
        assert "Firefox" in ff.js("navigator.userAgent")
        ff.get(f"{server}/#/runs/{runs[0]['id']}")
        ff.wait(
            "Number(document.querySelector('[data-chart=return]')?.dataset.points || 0) >= 3 && "
            "Number(document.querySelector('[data-chart=unique]')?.dataset.points || 0) > 0",
            30,
            "the run charts",
        )
        assert ff.js("document.querySelector('.badge-slot .badge').dataset.status") == "succeeded"
        time.sleep(0.5)
        ff.shot(SHOTS / "10-firefox-run.png")
        ff.get(f"{server}/#/analyses/{analyses[0]['id']}")
        ff.wait(
            "Number(document.querySelector('[data-chart=selection]')?.dataset.points || 0) >= 19",
            30,
            "the selection curve",
        )
        time.sleep(0.5)
        ff.shot(SHOTS / "11-firefox-analysis.png")
        assert ff.js("JSON.stringify(window.__studio.errors)") == "[]"
        errors = [
            e.get("text", "")
            for e in ff.logs
            if e.get("level") == "error" and e.get("type") == "javascript"
        ]
        assert not errors, errors
    finally:
        ff.close()

"""The collapse alert in a real headless Chromium against a real ``ilpo serve``: a tiny
MountainCar ILPO run (deterministic expert) collapses while the run page is open; the page
raises a browser notification and shows the alert card; "Try the mode prior" opens the
New-run form filled in for ILPO-MP with k from the dataset's analysis; "Stop the run" stops it.

The page notifies only for a *live* collapse event, so the order matters: the run's worker
waits at a gate (tests/gated_pipeline.py) until the page's stream is subscribed, the test
then waits on the run's stored collapse event (failing with the reason when the run ends its
latent phase without one) and only then on the page, which by then has had the event sent.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any
from urllib.parse import parse_qsl, urlsplit

import httpx
import pytest
from test_browser import Page, _serve

pytestmark = [pytest.mark.browser, pytest.mark.timeout(300)]

RECORDING = {"env": "MountainCar-v0", "expert": "deterministic", "size": 600, "seed": 0}
# Collapses at latent step ~295 (perplexity and the mutual-information proxy, quorum 2) and
# keeps training for ~2,000 steps after: the alert arrives while the run is active.
RUN = {
    "env": "MountainCar-v0",
    "method": "ilpo",
    "expert": "deterministic",
    "dataset_size": 600,
    "latent": {"epochs": 200},
    "collapse": {"window": 40},
    "remap": {"steps": 60, "eval_every": 30, "final_episodes": 1},
    "log_every": 5,
}

# The page's Notification API, recorded: headless Chromium shows no system notifications.
NOTIFICATION_SPY = """
window.__notifications = [];
window.Notification = class {
  constructor(title, options) { window.__notifications.push({ title, ...(options || {}) }); }
  static get permission() { return "granted"; }
  static requestPermission() { return Promise.resolve("granted"); }
};
"""


TERMINAL = {"succeeded", "failed", "cancelled", "stopped", "crashed", "incomplete"}


@pytest.fixture(scope="module")
def gate(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The file whose creation lets the server's runs start training."""
    return tmp_path_factory.mktemp("gate") / "open"


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory, gate: Path) -> Iterator[str]:
    env = {"ILPO_STUDIO_PIPELINE": "gated_pipeline:gated_pipeline", "ILPO_TEST_GATE": str(gate)}
    with _serve(tmp_path_factory.mktemp("alerts"), env_extra=env) as url:
        yield url


def collapse_event(api: httpx.Client, run_id: int, timeout: float) -> dict[str, Any]:
    """The run's first stored ``collapse`` event. Fails with the reason as soon as the run can
    no longer collapse (its latent phase finished, or the run ended); ``timeout`` only guards
    against a run that stops making progress."""
    deadline = time.monotonic() + timeout
    while True:
        run = api.get(f"/api/runs/{run_id}").json()
        events = api.get(f"/api/runs/{run_id}/events").json()  # read after the status
        hit = [e for e in events if e["kind"] == "collapse"]
        if hit:
            return hit[0]
        if any(e["kind"] == "phase" and e["message"] == "latent finished" for e in events):
            pytest.fail(f"run #{run_id} did not collapse: its latent phase finished without it")
        if run["status"] in TERMINAL:
            pytest.fail(
                f"run #{run_id} did not collapse: it ended {run['status']} "
                f"({run.get('error') or 'no error'}) before any collapse event"
            )
        if time.monotonic() > deadline:
            pytest.fail(
                f"run #{run_id} did not collapse in {timeout} s: status {run['status']}, "
                f"progress {run.get('progress')}"
            )
        time.sleep(0.2)


def test_collapse_alert_notification_mode_prior_form_and_stop(
    server: str, gate: Path, browser: Any
) -> None:
    p = Page(browser, server)
    api = httpx.Client(base_url=server, timeout=10)
    # the dataset's analysis: its cluster-count selection gives k for the mode prior. It
    # computes (in the analyses' own lane) while the run's worker starts and the page opens.
    analysis = api.post("/api/analyses", json={"recording": RECORDING}).json()

    spy = p.d.execute_cdp_cmd("Page.addScriptToEvaluateOnNewDocument", {"source": NOTIFICATION_SPY})
    run = api.post("/api/runs", json=RUN).json()
    browser.get(f"{server}/#/runs/{run['id']}")
    # the run page's document has the spy; the browser session is shared with other modules
    p.d.execute_cdp_cmd(
        "Page.removeScriptToEvaluateOnNewDocument", {"identifier": spy["identifier"]}
    )
    p.wait(lambda: p.find(".run-page"), 20, "the run page")
    # the page is subscribed to the run's stream and has read its log (events already in the
    # log are not "live"): only now may the run start training
    p.wait(lambda: p.finds(".conn[data-conn=live]"), 20, "the run's stream connected")
    p.wait(lambda: p.js("return document.querySelector('pre.log').textContent"), 20, "the log")
    assert api.get(f"/api/runs/{run['id']}").json()["status"] in ("queued", "running")
    # the page reads the analyses when the alert shows: this one is done before the run starts
    p.wait(
        lambda: api.get(f"/api/analyses/{analysis['id']}").json()["status"] == "succeeded",
        180,
        "the dataset analysis",
        interval=0.2,
    )
    k = api.get(f"/api/analyses/{analysis['id']}").json()["summary"]["selection"]["chosen_k"]
    gate.touch()
    # the run's collapse event, stored by the server (and sent on the stream the page holds)
    event = collapse_event(api, run["id"], 180)
    assert "mode collapse at latent step" in event["message"]
    # the live collapse event on the page: a notification and the alert card with its evidence
    p.wait(lambda: p.js("return window.__notifications.length"), 20, "a browser notification")
    note = p.js("return window.__notifications[0]")
    assert note["title"] == f"ILPO Studio: run #{run['id']} collapsed"
    assert "mode collapse at latent step" in note["body"]
    p.wait(lambda: p.find(".collapse-alert:not([hidden])"), 10, "the alert card")
    assert "Mode collapse" in p.find(".collapse-alert").text

    def form_link() -> dict[str, str]:
        href = p.find("[data-action='try-mode-prior']").get_attribute("href")
        return dict(parse_qsl(urlsplit(href).fragment.partition("?")[2]))

    query = p.wait(
        lambda: form_link().get("latents") == str(k) and form_link(),
        20,
        "the mode-prior link with the analysis' k",
    )
    # issue 29 (3): the form is filled from the collapsed run itself, budgets and all
    assert query == {"from": str(run["id"]), "method": "ilpo-mp", "latents": str(k)}
    link = p.find("[data-action='try-mode-prior']")
    assert f"k = {k}" in link.text
    # the signals that raised it are drawn live
    p.wait(lambda: p.points("signals") > 0, 20, "the collapse signals chart")
    p.shot("alert-01-run-collapsed")

    # "Stop the run" asks, then cancels the active run
    assert api.get(f"/api/runs/{run['id']}").json()["status"] == "running"
    p.js("window.confirm = () => true")
    p.click("[data-action='stop-on-collapse']")
    p.wait(
        lambda: api.get(f"/api/runs/{run['id']}").json()["status"] in ("cancelled", "stopped"),
        60,
        "the run stopped from the alert",
        interval=0.3,
    )

    # "Try the mode prior": the New-run form, filled in for ILPO-MP on the same data
    p.click("[data-action='try-mode-prior']")
    p.wait(lambda: p.finds("#f-latents-mode"), 20, "the New-run form")
    p.wait(
        lambda: (
            p.js("return document.querySelector('input[name=method]:checked')?.value") == "ilpo-mp"
        ),
        10,
        "ILPO-MP selected",
    )
    assert p.js("return document.querySelector('#f-latents-mode').value") == "custom"
    assert p.js("return document.querySelector('#f-latents-n').value") == str(k)
    assert p.js("return document.querySelector('[name=env]').value") == "MountainCar-v0"
    assert p.js("return document.querySelector('[name=dataset_size]').value") == "600"
    # like for like: the collapsed run's budgets, not the paper defaults (latent.epochs 50)
    budgets = p.js(
        "return ['latent.epochs', 'remap.steps', 'collapse.window', 'log_every']"
        ".map(n => document.querySelector(`[name='${n}']`)?.value)"
    )
    assert budgets == ["200", "60", "40", "5"], budgets
    p.shot("alert-02-mode-prior-form")

"""Issue 29's dashboard defects in a real headless Chromium against a real ``ilpo serve``
(one server for the module, external runs written through the ingest API: no training).

- (1) a repeat visit asks the server for no dashboard file: every module, the stylesheet
  and plotly.js come from one versioned URL, from the browser's cache;
- (4) Compare groups like for like by default (runs of another budget or |Z| are another
  group), a group's mean stops at its shortest run, a coarser grouping is flagged as mixed;
- (7) leaving the Paper page frees its charts without a console error;
- (10) a run that has collapsed offers no "Notify me on collapse", and its alert says "Mode
  collapse" once;
- (5) an external run's own metrics are drawn, a panel per namespace, with no ILPO
  placeholder or ticked phase; a panel the user adds is kept in the address;
- (6) ILPO-MP's pre-training leads the first screen, live, until latent learning starts;
  (10) a collapsed run's page quotes one onset step; (14) blocked notifications get a hint;
- (2) the analysis page's cluster-count chart keeps its right axis title (the deciding
  Calinski-Harabasz scores) clear of the mode bar at 1,400 and 390 px.
"""

from __future__ import annotations

import contextlib
import re
import threading
import time
from collections.abc import Iterator
from typing import Any

import httpx
import pytest
from chromium import goto
from test_browser import Page, _serve

pytestmark = [pytest.mark.browser, pytest.mark.timeout(300)]


# The selection chart's analysis (test_selection_charts_right_axis_title_clears_the_mode_bar),
# started with the server: it records and clusters while the other tests run.
SELECTION_ANALYSIS: dict[str, int] = {}


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    with _serve(tmp_path_factory.mktemp("issue29")) as url:
        recording = {"env": "CartPole-v1", "size": 600}
        job = httpx.post(f"{url}/api/analyses", json={"recording": recording}, timeout=30)
        assert job.status_code in (200, 201, 202), job.text
        SELECTION_ANALYSIS["id"] = int(job.json()["id"])
        yield url


@pytest.fixture(autouse=True)
def patient(browser: Any) -> Iterator[None]:
    """A first visit on a machine at full load takes more than the default 30 s."""
    browser.set_page_load_timeout(180)
    yield
    browser.set_page_load_timeout(30)


def _external(
    url: str, name: str, stop: threading.Event, events: list[dict[str, str]] | None = None
) -> int:
    """A running external ILPO run with a few points (and ``events``; collapsed with them),
    kept alive by heartbeats until ``stop`` is set."""
    created = httpx.post(
        f"{url}/api/runs/external",
        json={"name": name, "env": "CartPole-v1", "method": "ilpo", "config": {"seed": 0}},
        timeout=30,
    ).json()
    run_id = int(created["run"]["id"])
    headers = {"Authorization": f"Bearer {created['ingest_token']}"}
    unique = 1.0 if events else 3.0
    metrics = {"latent/unique_latents": unique, "latent/collapsed": float(unique < 2)}
    points = [{"step": s, "metrics": metrics} for s in range(0, 100, 5)]
    body = {"seq": 0, "points": points, "events": events or []}
    resp = httpx.post(f"{url}/api/ingest/{run_id}", json=body, headers=headers, timeout=30)
    assert resp.status_code == 200, resp.text

    def beat() -> None:  # an empty batch is a heartbeat: the run stays "running"
        while not stop.wait(3):
            with contextlib.suppress(httpx.HTTPError):
                httpx.post(f"{url}/api/ingest/{run_id}", json={}, headers=headers, timeout=30)

    threading.Thread(target=beat, daemon=True).start()
    return run_id


def _studio_page(p: Page, name: str, timeout: float = 30) -> None:
    p.wait(lambda: p.js("return window.__studio.page && window.__studio.page.name") == name,
           timeout, f"the {name} page")  # fmt: skip


# -m slow: it repeats in Chromium what test_app_dashboard.py's
# test_dashboard_files_are_versioned_and_cached_for_good asserts of every file the page and its
# modules name (one version, immutable for a year), and bench/bench_run_page_load.py prints a
# repeat visit's revalidated files; two cold loads of plotly.js cost 11-14 s of the suite.
@pytest.mark.slow
def test_repeat_visit_asks_for_no_dashboard_file(server: str, browser: Any) -> None:
    p = Page(browser, server)
    for _ in range(2):  # the first visit fills the cache, the second is the repeat visit
        p.d.get("about:blank")
        p.d.get(f"{server}/#/runs")
        p.wait(lambda: p.js("return typeof window.Plotly") == "object", 60, "plotly.js")
        time.sleep(0.5)
    files = p.js("""
        return performance.getEntriesByType('resource')
          .filter(r => new URL(r.name).origin === location.origin)
          .filter(r => !new URL(r.name).pathname.startsWith('/api/'))
          .map(r => ({path: new URL(r.name).pathname, transfer: r.transferSize}));""")
    paths = [f["path"] for f in files]
    assert any(path.endswith("/js/app.js") for path in paths), paths
    assert any(path.endswith("/vendor/plotly.min.js") for path in paths), paths
    # every file under one version; none went to the server again (not even a 304)
    assert all(path.startswith("/assets/") for path in paths), paths
    assert len({path.split("/")[2] for path in paths}) == 1, paths
    fetched = [f for f in files if f["transfer"] > 0]
    assert fetched == [], fetched


def test_leaving_the_paper_page_frees_its_charts(server: str, browser: Any) -> None:
    p = Page(browser, server)
    p.d.get(f"{server}/#/paper")
    _studio_page(p, "paper")
    p.wait(lambda: p.js("return document.querySelectorAll('.js-plotly-plot').length") > 0, 60,
           "the Paper page's charts")  # fmt: skip
    drawn = p.js(
        "window.__paperPlots = [...document.querySelectorAll('.js-plotly-plot')];"
        " window.__studio.errors.length = 0; return window.__paperPlots.length"
    )
    p.read_console()
    p.console.clear()
    p.d.execute_script("location.hash = '#/runs'")
    p.wait(lambda: p.js("return window.__studio.page && window.__studio.page.name") == "runs",
           30, "the runs page")  # fmt: skip
    # purged: Plotly drops a chart's layout and data (the old cleanup threw on `s.plot`)
    p.wait(
        lambda: p.js("return window.__paperPlots.every(el => !el._fullLayout && !el.data)"),
        10,
        "every Paper chart purged",
    )
    assert drawn >= 3
    errors = [e["message"] for e in p.read_console() if e.get("level") == "SEVERE"]
    assert errors == [] and p.js("return window.__studio.errors") == [], errors


def test_a_collapsed_run_offers_no_collapse_notification(
    server: str, browser: Any, request: pytest.FixtureRequest
) -> None:
    p = Page(browser, server)
    stop = threading.Event()
    request.addfinalizer(stop.set)
    # a run that has not collapsed, for the contrast
    healthy = _external(server, "still-training", stop)
    collapsed = _external(
        server,
        "collapsed",
        stop,
        events=[{"kind": "collapse", "message": "mode collapse at step 60: flagged signals"}],
    )
    goto(p, f"#/runs/{healthy}", ".run-page", 30)
    # headless Chromium has the Notification API with the permission still to be asked
    permission = p.js("return window.Notification ? Notification.permission : 'none'")
    if permission == "default":
        p.wait(lambda: p.finds("[data-action='notify-permission']"), 10, "Notify me (healthy)")
    goto(p, f"#/runs/{collapsed}", ".collapse-alert:not([hidden])", 30)
    text = p.find(".collapse-alert").text
    assert text.startswith("Mode collapse at step 60"), text
    assert "mode collapse mode collapse" not in text.lower()
    # one red box: the verdict card defers to the alert while the run trains
    p.wait(lambda: p.js("return document.querySelector('.verdict').dataset.verdict") != "bad",
           10, "the verdict card not red under the alert")  # fmt: skip
    time.sleep(0.5)
    assert p.finds("[data-action='notify-permission']") == []


def test_new_run_form_starts_ilpo_mp_at_the_sweeps_latents(server: str, browser: Any) -> None:
    # issue 29 (9): |Z| was the number of actions on New run and `auto` on Sweeps
    p = Page(browser, server)
    p.d.get(f"{server}/#/new")
    p.wait(lambda: p.finds("#f-latents-mode"), 30, "the New-run form")
    mode = "return document.querySelector('#f-latents-mode').value"
    for method, expected in (("ilpo-mp", "auto"), ("guided", "auto"), ("ilpo", "default")):
        p.click(f"label.radio-card[data-value='{method}']")
        p.wait(lambda m=expected: p.js(mode) == m, 5, f"|Z| {expected} for {method}")
    # chosen by hand, it stays
    p.js("const s = document.querySelector('#f-latents-mode'); s.value = 'custom';"
         " s.dispatchEvent(new Event('change', {bubbles: true}))")  # fmt: skip
    p.click("label.radio-card[data-value='ilpo-mp']")
    assert p.js(mode) == "custom"


def test_pages_fit_the_screen_at_390_and_1400_px(server: str, browser: Any) -> None:
    # issue 29 (12): the Paper page was 821 px wide on a 390 px phone; at 1,400 px the runs
    # table hid Created and the actions behind a scrollbar
    p = Page(browser, server)
    stop = threading.Event()
    try:
        for i in range(3):
            _external(server, f"a-fairly-long-run-name-{i}", stop)
        browser.set_window_size(390, 900)
        goto(p, "#/paper", ".page.paper", 30)
        _studio_page(p, "paper")
        time.sleep(1)
        wide = p.js("return document.documentElement.scrollWidth - window.innerWidth")
        assert wide <= 0, f"the Paper page is {wide} px wider than a 390 px screen"
        # and every claim's verdict is on the screen, not behind the claims table's scrollbar
        # (the 7-column table scrolled inside its card, its verdicts cut at the edge)
        off = p.js("""
            return [...document.querySelectorAll('.paper-claims .verdict-chip')]
              .map((c) => c.getBoundingClientRect())
              .filter((r) => r.width === 0 || r.left < 0 || r.right > window.innerWidth).length;""")
        assert p.js("return document.querySelectorAll('.paper-claims .verdict-chip').length") > 0
        assert off == 0, f"{off} claim verdicts off a 390 px screen"
        browser.set_window_size(1400, 900)
        goto(p, "#/runs", ".runs-table", 30)
        p.wait(lambda: len(p.finds(".runs-table tbody tr")) >= 3, 30, "the runs table")
        hidden = p.js("""
            const t = document.querySelector('.runs-table');
            let el = t; let worst = 0;
            for (; el && el !== document.body; el = el.parentElement)
              worst = Math.max(worst, el.scrollWidth - el.clientWidth);
            return worst;""")
        assert hidden <= 1, f"{hidden} px of the runs table hidden behind a scrollbar"
    finally:
        stop.set()
        browser.set_window_size(1280, 900)


def test_sweep_page_states_its_budgets(server: str, browser: Any) -> None:
    # issue 29 (13): the sweep page never said what its members trained with
    body = {"env": "CartPole-v1", "methods": ["ilpo"], "experts": ["deterministic"],
            "seeds": 1, "remaps": 1,
            "run": {"dataset_size": 300, "latent": {"epochs": 2}}}  # fmt: skip
    sweep = httpx.post(f"{server}/api/sweeps", json=body, timeout=30).json()
    p = Page(browser, server)
    goto(p, f"#/sweeps/{sweep['id']}", "[data-budgets]", 30)
    _studio_page(p, "sweep")
    p.wait(lambda: "latent learning 2 epochs" in p.row_text("[data-budgets]"), 30, "budgets")
    text = p.row_text("[data-budgets]")
    assert "300 transitions" in text and "remapping 1,000 steps" in text, text
    assert p.js("return window.__studio.errors") == []
    httpx.post(f"{server}/api/sweeps/{sweep['id']}/cancel", timeout=30)


def test_sweep_form_counts_runs_shows_defaults_and_asks_first(server: str, browser: Any) -> None:
    # issue 29 (8): the defaults queued 48 paper-budget runs in one click, budgets blank
    p = Page(browser, server)
    goto(p, "#/sweeps/new", "#sw-run-count", 30)
    _studio_page(p, "new-sweep")
    p.wait(lambda: p.row_text("#sw-run-count") == "48 runs", 20, "the run count")
    assert p.js("return document.querySelector('#sw-latent-epochs').placeholder") == "default 50"
    # issue 29 (Also build): the sweep's cost estimate, 48 paper-budget runs in 4 groups,
    # hours of a worker (checked here, on the one load of this form)
    sweep_line = "#sw-estimate .estimate-line"
    p.wait(lambda: p.row_text(sweep_line).startswith("Estimate: 48 runs in 4 groups: about "),
           20, "the sweep's estimate")  # fmt: skip
    assert "on 2 workers" in p.row_text(sweep_line)
    before = httpx.get(f"{server}/api/sweeps", timeout=30).json()["total"]
    p.js("window.__asked = []; window.confirm = (m) => { window.__asked.push(m); return false; }")
    p.click("#sw-submit")
    p.wait(lambda: p.js("return window.__asked.length"), 10, "the confirmation")
    asked = p.js("return window.__asked[0]")
    assert asked.startswith("This sweep queues 48 runs (") and "worker-hours" in asked, asked
    time.sleep(1)
    assert httpx.get(f"{server}/api/sweeps", timeout=30).json()["total"] == before
    p.set_input("sw-seeds", "2")
    p.wait(lambda: p.row_text(sweep_line).startswith("Estimate: 8 runs in 4 groups"), 10,
           "the estimate follows the sweep form")  # fmt: skip
    assert p.row_text("#sw-run-count") == "8 runs"
    p.set_input("sw-seeds", "1")
    p.wait(lambda: p.row_text("#sw-run-count") == "4 runs", 10, "the count follows the form")


def _run(url: str, create: dict[str, Any], *batches: dict[str, Any]) -> tuple[int, Any]:
    """An external run written through the ingest API; returns its id and a poster of more
    batches (seq numbered on)."""
    created = httpx.post(f"{url}/api/runs/external", json=create, timeout=30).json()
    run_id = int(created["run"]["id"])
    headers = {"Authorization": f"Bearer {created['ingest_token']}"}
    seq = iter(range(10_000))

    def post(body: dict[str, Any]) -> None:
        resp = httpx.post(f"{url}/api/ingest/{run_id}", json={"seq": next(seq), **body},
                          headers=headers, timeout=30)  # fmt: skip
        assert resp.status_code == 200, resp.text

    for body in batches:
        post(body)
    return run_id, post


def _card_top(p: Page, card: str) -> float:
    return float(p.js(f"return document.querySelector(\"[data-card='{card}']\")"
                      ".getBoundingClientRect().top"))  # fmt: skip


def test_run_page_draws_external_metrics_and_keeps_added_panels(server: str, browser: Any) -> None:
    # issue 29 (5): train/loss and train/lr were stored, listed, and never drawn; the page
    # showed ILPO's placeholders and ticked every phase green
    p = Page(browser, server)
    points = [{"step": s, "metrics": {"train/loss": 2.0 / (1 + s), "train/lr": 3e-4}}
              for s in range(0, 50, 5)]  # fmt: skip
    rid, post = _run(
        server,
        {"name": "own-script", "env": "CartPole-v1", "method": "ppo", "config": {}},
        {"points": points},
    )
    goto(p, f"#/runs/{rid}", ".run-page", 30)
    p.wait(lambda: p.points("ns-train") >= 20, 30, "the train/ panel drawn")
    assert p.js("return document.querySelector('#plot-ns-train').data.map(t => t.name)") == [
        "loss", "lr"]  # fmt: skip
    # no ILPO placeholder, no phase checklist, nothing ticked
    shown = p.js("return [...document.querySelectorAll('[data-card]')]"
                 ".filter(c => !c.hidden).map(c => c.dataset.card)")  # fmt: skip
    assert shown == ["ns-train"], shown
    assert p.finds(".stepper .step-done") == [] and p.finds(".stepper:not([hidden]) .step") == []
    assert "latent actions" not in p.row_text(".meta-chips")
    # live: a new point arrives over the stream
    post({"points": [{"step": 60, "metrics": {"train/loss": 0.01}}]})
    p.wait(lambda: p.points("ns-train") >= 21, 15, "the live point drawn")
    # a panel of the user's own: kept in the address, drawn again after a reload
    p.click("[data-action='add-panel']")
    p.click(".panel-picker input[data-key='train/lr']")
    p.click("[data-action='add-panel-ok']")
    p.wait(lambda: "panels=train/lr" in p.hash(), 5, "the panel in the address")
    p.d.refresh()
    p.wait(lambda: p.finds("[data-user] .plot[data-points='10']"), 30, "the panel after a reload")
    assert p.row_text("[data-user] .card-title") == "train/lr"
    assert p.js("return window.__studio.errors") == []


def test_run_page_leads_with_pretraining_and_quotes_one_onset(
    server: str, browser: Any, request: pytest.FixtureRequest
) -> None:
    # issue 29 (6): for ILPO-MP's first minutes the only live chart was the 7th card
    p = Page(browser, server)
    pre = [
        {"step": s, "metrics": {"pretrain/loss_total": 1 / (1 + s), "pretrain/label_accuracy": 0.5}}
        for s in range(0, 40, 10)
    ]
    rid, post = _run(
        server,
        {"name": "mp", "env": "CartPole-v1", "method": "ilpo-mp", "config": {"latents": 2}},
        {"points": pre, "progress": {"phase": "pretrain", "step": 40, "total": 400}},
    )
    browser.set_window_size(1400, 900)
    request.addfinalizer(lambda: browser.set_window_size(1280, 900))
    # (14) notifications blocked in the browser's settings: a hint, not a vanished button
    origin = server.rstrip("/")
    p.d.execute_cdp_cmd("Browser.setPermission", {"permission": {"name": "notifications"},
                        "setting": "denied", "origin": origin})  # fmt: skip
    request.addfinalizer(lambda: p.d.execute_cdp_cmd("Browser.resetPermissions", {}))
    p.d.get("about:blank")
    p.d.get(f"{server}/#/runs/{rid}")
    p.wait(lambda: p.points("pretrain-loss") >= 4, 30, "the pre-training chart")
    height = p.js("return window.innerHeight")
    top = _card_top(p, "pretrain-loss")
    assert top + 300 < height, f"the pre-training chart starts at {top} px of {height}"
    assert "Now: pre-training step 40 of 400" in p.row_text(".chart-now")
    assert "blocked" in p.row_text("[data-notify='blocked']")
    # live, then replaced by latent learning's diagnostics when it starts
    post({"points": [{"step": 50, "metrics": {"pretrain/loss_total": 0.02}}]})
    p.wait(lambda: p.points("pretrain-loss") >= 5, 15, "the live pre-training point")
    latent = [{"step": s, "metrics": {"latent/unique_latents": 2.0}} for s in range(0, 30, 10)]
    post({"points": latent, "progress": {"phase": "latent", "step": 30, "total": 300}})
    p.wait(lambda: _card_top(p, "unique") < _card_top(p, "pretrain-loss"), 15, "latent first")
    p.wait(lambda: p.points("unique") >= 3, 15, "latent learning's points")
    assert not p.js("return document.querySelector('.chart-now').offsetParent")

    # (10) a collapsed run's page quotes one onset step, the verdict's
    flagged = (("unique_latents", 498), ("perplexity", 350), ("mutual_information", 520))
    ev = [
        {"signal": name, "rule": "r", "votes": True, "flagged": True, "value": 0.1, "since": since}
        for name, since in flagged
    ]
    collapse = {
        "state": "collapsed", "collapsed": True, "ever_collapsed": True,
        "first_collapse_step": 350, "alarm_step": 250, "collapsed_fraction": 0.5,
        "flagged_fraction": 0.45, "longest_streak": 502, "final_unique_latents": 1,
        "mean_unique_latents_end": 1.0, "steps": 1000, "threshold": 1, "window": 100,
        "verdict": "mode collapse: the latent policy used <= 1 latent action(s) per batch for"
        " the last 502 batches (since step 498); 45% of all batches were in a collapse",
        "evidence": ev,
    }  # fmt: skip
    done, _ = _run(
        server,
        {"name": "collapsed-done", "env": "CartPole-v1", "method": "ilpo", "config": {}},
        {
            "points": latent,
            "events": [{"kind": "collapse", "message": "mode collapse at step 560"}],
        },
        {"result": {"final_return": 22.0, "collapse": collapse}, "final": "succeeded"},
    )
    p.js(f"location.hash = '#/runs/{done}'")  # the router's page change: no document reload
    p.wait(lambda: "step 498" in p.row_text(".collapse-alert"), 30, "the alert with the onset")
    p.wait(lambda: p.finds(".events .event"), 10, "the events")
    # what the page shows (the evidence folded away, as it opens): every onset it quotes
    text = p.js("return document.querySelector('.run-page').innerText")
    onsets = set(re.findall(r"(?:since|from|collapse at|onset)\s+step (\d+)", text))
    assert onsets == {"498"}, onsets


def test_forms_estimate_the_cost_live_and_ask_above_the_threshold(
    server: str, browser: Any
) -> None:
    # issue 29 (Also build): a cost estimate before a run or sweep starts (members,
    # worker-hours from measured throughput), and a confirmation above a threshold; the sweep
    # form's are checked in test_sweep_form_counts_runs_shows_defaults_and_asks_first
    p = Page(browser, server)
    runs_before = httpx.get(f"{server}/api/runs", timeout=30).json()["total"]
    goto(p, "#/new", "#run-estimate", 30)
    _studio_page(p, "new")
    line = "#run-estimate .estimate-line"
    p.wait(lambda: p.row_text(line).startswith("Estimate: 1 run: about "), 20, "the estimate")
    # no finished run of CartPole on this server: the default calibration, said so
    assert "default calibration" in p.row_text(line)
    assert p.js("return document.querySelector('#run-estimate').dataset.basedOn") == "0"
    assert p.finds("#run-estimate [data-phase='latent']")  # the phases, under "per phase"
    # it follows the form: 20 seeds are 20 runs, above the 12 that need a confirmation
    p.set_input("f-seed", "0-19")
    p.wait(lambda: p.row_text(line).startswith("Estimate: 20 runs:"), 10, "20 runs estimated")
    p.js("window.__asked = []; window.confirm = (m) => { window.__asked.push(m); return false; }")
    p.click('[data-action="submit-run"]')
    p.wait(lambda: p.js("return window.__asked.length"), 10, "the confirmation")
    assert p.js("return window.__asked[0]").startswith("This starts 20 runs: about ")
    # one run of 5,000 latent epochs is hours of a worker: asked too
    p.set_input("f-seed", "0")
    p.set_input("f-latent.epochs", "5000")
    p.wait(lambda: p.js("return +document.querySelector('#run-estimate').dataset.workerHours") > 1,
           10, "over an hour estimated")  # fmt: skip
    p.click('[data-action="submit-run"]')
    p.wait(lambda: p.js("return window.__asked.length") == 2, 10, "the second confirmation")
    asked = p.js("return window.__asked[1]")
    assert asked.startswith("This starts 1 run: about ") and "worker-hours" in asked, asked
    time.sleep(0.5)
    assert httpx.get(f"{server}/api/runs", timeout=30).json()["total"] == runs_before


def _finished(url: str, name: str, config: dict[str, Any], last: int) -> int:
    """A finished external CartPole ILPO-MP run of ``config`` with eval/return up to ``last``."""
    created = httpx.post(
        f"{url}/api/runs/external",
        json={"name": name, "env": "CartPole-v1", "method": "ilpo-mp", "config": config},
        timeout=30,
    ).json()
    run_id = int(created["run"]["id"])
    points = [{"step": s, "metrics": {"eval/return": 10.0 + s}} for s in range(0, last + 1, 10)]
    body = {"seq": 0, "points": points, "final": "succeeded"}
    headers = {"Authorization": f"Bearer {created['ingest_token']}"}
    resp = httpx.post(f"{url}/api/ingest/{run_id}", json=body, headers=headers, timeout=30)
    assert resp.status_code == 200, resp.text
    return run_id


def test_compare_groups_like_for_like_by_default(server: str, browser: Any) -> None:
    # issue 29 (4): the default group mixed budgets and |Z| ("329.1 +- 150.1, n = 3 runs"),
    # and past the shortest run the "mean" was one run drawn without a band
    base = {"seed": 0, "expert": "deterministic", "latents": 3, "latent": {"epochs": 5}}
    ids = [
        _finished(server, "like-a", base, 100),
        _finished(server, "like-b", {**base, "seed": 1}, 50),  # the same config: one group
        _finished(server, "like-epochs", {**base, "latent": {"epochs": 10}}, 100),
        _finished(server, "like-z", {**base, "latents": 4}, 100),
    ]
    p = Page(browser, server)
    goto(p, f"#/compare?ids={','.join(map(str, ids))}", ".compare-envs", 30)
    _studio_page(p, "compare")
    groups = "return window.__studio.page.view?.envs[0].groups.map(g => [g.members.map(r => r.id), g.mixed.length, g.mean && g.mean.steps.at(-1)])"  # noqa: E501
    p.wait(lambda: p.js(groups) and len(p.js(groups)) == 3, 20, "the groups")
    assert p.js(groups) == [[ids[:2], 0, 50], [[ids[2]], 0, 100], [[ids[3]], 0, 100]]
    assert p.finds(".mixed-flag") == [] and not p.find(".mixed-note").is_displayed()
    # the paper's coarser grouping keeps them together, flagged
    p.js("const s = document.querySelector('select[name=group]'); s.value = 'paper';"
         " s.dispatchEvent(new Event('change'));")  # fmt: skip
    p.wait(lambda: len(p.js(groups)) == 1, 5, "one paper group")
    assert p.js(groups) == [[ids, 2, 50]]
    assert len(p.finds(".groups-table .mixed-flag")) == 1 and p.find(".mixed-note").is_displayed()
    assert "latent.epochs 5 / 10, latents 3 / 4" in p.row_text(".mixed-note")
    assert p.js("return window.__studio.errors") == []


# The right axis title's and the mode bar's boxes in the selection chart, measured with the
# pointer on the chart (the bar shows on hover), in client pixels.
_SELECTION_BOXES = """
const el = document.querySelector('[data-chart=selection]');
const box = (e) => { if (!e) return null; const r = e.getBoundingClientRect();
  return {left: r.left, right: r.right, top: r.top, bottom: r.bottom, w: r.width, h: r.height}; };
const legend = [...el.querySelectorAll('.infolayer .legend .legendtext')];
return {bar: box(el.querySelector('.modebar')), title: box(el.querySelector('.y2title')),
        text: el.querySelector('.y2title')?.textContent || '', chart: box(el),
        legend: legend.map((t) => box(t).right)};"""


def test_selection_charts_right_axis_title_clears_the_mode_bar(server: str, browser: Any) -> None:
    # issue 29 (2) follow-up: the Calinski-Harabasz axis title (right, deciding k) ran up
    # under Plotly's mode bar at the chart's top right, which covered it on hover
    from selenium.webdriver.common.action_chains import ActionChains

    analysis_id = SELECTION_ANALYSIS["id"]
    p = Page(browser, server)
    try:
        for width in (1400, 390):
            browser.set_window_size(width, 900)
            goto(p, f"#/analyses/{analysis_id}", ".analysis-page", 30)
            p.wait(lambda: p.points("selection") >= 5, 120, "the selection chart")
            chart = p.find("[data-chart=selection]")
            p.js("arguments[0].scrollIntoView({block: 'center'})", chart)
            ActionChains(browser).move_to_element(chart).perform()
            p.wait(lambda: p.js(_SELECTION_BOXES)["bar"], 10, "the mode bar")
            time.sleep(0.5)  # a resize redraw settles
            boxes = p.js(_SELECTION_BOXES)
            bar, title = boxes["bar"], boxes["title"]
            assert title and title["h"] > 0 and "Calinski" in boxes["text"], boxes
            assert bar["w"] > 0 and bar["h"] > 0, boxes
            apart = (bar["right"] <= title["left"] or title["right"] <= bar["left"]
                     or bar["bottom"] <= title["top"] or title["bottom"] <= bar["top"])  # fmt: skip
            assert apart, f"at {width} px the mode bar {bar} covers the right axis title {title}"
            # and the longer legend entry (the title's "higher is better") stays on the chart
            assert len(boxes["legend"]) == 4, boxes
            assert max(boxes["legend"]) <= boxes["chart"]["right"], boxes
    finally:
        browser.set_window_size(1280, 900)

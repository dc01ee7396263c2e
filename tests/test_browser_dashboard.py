"""The dashboard's regression tests for issue 10, in a real headless Chromium against a real
``ilpo serve`` (one server and one browser for the module).

Data: tiny real CartPole runs (two of seed 0, one of seed 1 with another latent budget), a
tiny MountainCar run, a real analysis, and two external runs written through the ingest API:
a "paper-sized" CartPole run (20 series of 6,000 points, the volume a finished paper run
logs) for the page-load figure, and an Acrobot run whose return is a random policy's.
Screenshots go to ``artifacts/screenshots/dash-*.png``; the page-load figure is printed and
written to ``artifacts/screenshots/dash-timing.json``.
"""

from __future__ import annotations

import json
import math
import re
import time
from collections.abc import Iterator
from typing import Any

import httpx
import pytest
from chromium import DRAW_TIMES, LOAD_FIGURES, goto
from test_browser import HEIGHT, SHOTS, TINY, WIDTH, Page, _serve

pytestmark = [pytest.mark.browser, pytest.mark.timeout(420)]

TINY_CONFIG: dict[str, Any] = {
    "env": "CartPole-v1",
    "method": "ilpo-mp",
    "expert": "deterministic",
    "dataset_size": int(TINY["dataset_size"]),
    "pretrain": {"epochs": 2},
    "latent": {"epochs": 4},
    "remap": {"steps": 150, "eval_every": 30, "final_episodes": 1},
    "log_every": 5,
}

# The module's finished runs: seconds each (the runs page, compare and phone tests read
# them; none watches them train). Run c differs in latent.epochs (the config diff).
STUDIO_RUN: dict[str, Any] = {
    **TINY_CONFIG,
    "dataset_size": 300,
    "pretrain": {"epochs": 1},
    "latent": {"epochs": 2},
    "remap": {"steps": 60, "eval_every": 30, "final_episodes": 1},
}

# Intervals of 5 s or more run every 300 ms: the clocks of the runs table (30 s in the old
# code) tick within a test's patience.
FAST_TIMERS = """
(() => {
  const orig = window.setInterval.bind(window);
  window.setInterval = (fn, ms, ...args) => orig(fn, ms >= 5000 ? 300 : ms, ...args);
})();
"""


def _ingest(url: str, body: dict[str, Any]) -> dict[str, Any]:
    """An external run written through the ingest API: points, then its summary, then done."""
    created = httpx.post(f"{url}/api/runs/external", json=body["create"], timeout=10).json()
    run_id = created["run"]["id"]
    headers = {"Authorization": f"Bearer {created['ingest_token']}"}
    for seq, chunk in enumerate(body["chunks"]):
        resp = httpx.post(
            f"{url}/api/ingest/{run_id}", json={"seq": seq, **chunk}, headers=headers, timeout=60
        )
        assert resp.status_code == 200, resp.text
    return created["run"]


def _paper_run(url: str) -> int:
    """20 series x 6,000 points: about what a finished paper CartPole run holds."""
    n = 6000
    keys = [
        "latent/unique_latents", "latent/collapsed", "latent/loss_min", "latent/loss_exp",
        "latent/loss_total", "latent/usage_entropy", "latent/policy_entropy",
        "latent/usage/0", "latent/usage/1", "latent/min_wins/0", "latent/min_wins/1",
        "pretrain/loss_dynamics", "pretrain/loss_policy", "pretrain/loss_total",
        "pretrain/label_accuracy", "remap/loss", "remap/zstar/0", "remap/zstar/1",
        "remap/episode_return", "eval/return",
    ]  # fmt: skip
    chunks = []
    for start in range(0, n, 1000):
        points = []
        for step in range(start, start + 1000):
            t = step / n
            m = {}
            for i, k in enumerate(keys):
                if k == "eval/return" and step % 200:
                    continue
                if k == "latent/unique_latents":
                    m[k] = 2.0 - 0.3 * math.sin(step / 50)
                elif k == "latent/collapsed":
                    m[k] = 0.0
                elif k.endswith("/0"):
                    m[k] = 0.5 + 0.1 * math.sin(step / 30)
                elif k.endswith("/1"):
                    m[k] = 0.5 - 0.1 * math.sin(step / 30)
                elif "return" in k:
                    m[k] = 20 + 470 * t + 10 * math.sin(step)
                else:
                    m[k] = (1.0 + i) * math.exp(-3 * t) + 0.01 * math.sin(step * (i + 1))
            points.append({"step": step, "metrics": m})
        chunks.append(
            {"points": points, "progress": {"phase": "latent", "step": start, "total": n}}
        )
    summary = {
        "env": "CartPole-v1", "method": "ilpo-mp", "expert": "deterministic", "seed": 0,
        "latents": 2, "final_return": 487.0, "expert_return": 500.0, "random_return": 22.0,
        "normalized_score": (487 - 22) / (500 - 22),
        "collapse": {
            "state": "healthy", "collapsed": False, "ever_collapsed": False,
            "collapsed_fraction": 0.0, "flagged_fraction": 0.0, "longest_streak": 0,
            "final_unique_latents": 2, "mean_unique_latents_end": 1.9, "steps": n,
            "threshold": 1, "window": 500,
            "verdict": "no mode collapse: 1.9 unique latent actions per batch over the last"
            " 500 batches; 0% of batches used <= 1 latent action(s)",
        },
    }  # fmt: skip
    chunks.append({"result": summary, "final": "succeeded"})
    body = {
        "create": {
            "name": "paper-size",
            "env": "CartPole-v1",
            "method": "ilpo-mp",
            "config": {
                "env": "CartPole-v1",
                "method": "ilpo-mp",
                "seed": 0,
                "expert": "deterministic",
            },
        },
        "chunks": chunks,
    }
    return int(_ingest(url, body)["id"])


def _random_level_run(url: str) -> int:
    """Acrobot at a random policy's return with a healthy latent phase (issue item 3)."""
    points = [
        {"step": s, "metrics": {"latent/unique_latents": 3.0, "eval/return": -500.0}}
        for s in range(0, 50, 5)
    ]
    summary = {
        "env": "Acrobot-v1", "final_return": -500.0, "expert_return": -80.0,
        "random_return": -500.0, "normalized_score": 0.0, "latents": 3,
        "collapse": {
            "state": "healthy", "collapsed": False, "ever_collapsed": False,
            "collapsed_fraction": 0.02, "flagged_fraction": 0.0, "longest_streak": 3,
            "final_unique_latents": 1, "mean_unique_latents_end": 2.8, "steps": 10,
            "threshold": 1, "window": 500,
            "verdict": "no mode collapse: 2.8 unique latent actions per batch over the last"
            " 10 batches; 2% of batches used <= 1 latent action(s)",
        },
    }  # fmt: skip
    body = {
        "create": {
            "name": "acrobot-random",
            "env": "Acrobot-v1",
            "method": "ilpo",
            "config": {"seed": 0},
        },
        "chunks": [{"points": points}, {"result": summary, "final": "succeeded"}],
    }
    return int(_ingest(url, body)["id"])


def _wait_done(api: httpx.Client, ids: list[int], timeout: float = 240) -> None:
    deadline = time.monotonic() + timeout
    while True:
        statuses = {i: api.get(f"/api/runs/{i}").json()["status"] for i in ids}
        bad = {i: s for i, s in statuses.items() if s in ("failed", "crashed", "cancelled")}
        assert not bad, {i: api.get(f"/api/runs/{i}").json()["error"] for i in bad}
        if all(s == "succeeded" for s in statuses.values()):
            return
        assert time.monotonic() < deadline, f"runs did not finish: {statuses}"
        time.sleep(0.5)


@pytest.fixture(scope="module")
def studio(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[str, Any]]:
    # Runs start through the gate (tests/gated_pipeline.py), open unless a test closes it:
    # runs that only need to hold the worker slots then wait without using the CPU.
    root = tmp_path_factory.mktemp("dash")
    gate = root / "gate"
    gate.touch()
    env = {"ILPO_STUDIO_PIPELINE": "gated_pipeline:gated_pipeline", "ILPO_TEST_GATE": str(gate)}
    with _serve(root, env_extra=env) as url:
        api = httpx.Client(base_url=url, timeout=30)
        ids = {}
        ids["a"] = api.post(
            "/api/runs", json={**STUDIO_RUN, "seed": 0}, params={"name": "cp-a"}
        ).json()["id"]
        ids["b"] = api.post(
            "/api/runs", json={**STUDIO_RUN, "seed": 0}, params={"name": "cp-b"}
        ).json()["id"]
        ids["c"] = api.post(
            "/api/runs", json={**STUDIO_RUN, "seed": 1, "latent": {"epochs": 1}}
        ).json()["id"]
        mc = {**STUDIO_RUN, "env": "MountainCar-v0", "seed": 0}
        ids["mc"] = api.post("/api/runs", json=mc).json()["id"]
        ids["paper"] = _paper_run(url)
        ids["acrobot"] = _random_level_run(url)
        _wait_done(api, [ids["a"], ids["b"], ids["c"], ids["mc"]])
        yield {"url": url, "api": api, "ids": ids, "gate": gate}


@pytest.fixture
def page(studio: dict[str, Any], browser: Any) -> Iterator[Page]:
    browser.set_window_size(WIDTH, HEIGHT)
    p = Page(browser, studio["url"])
    yield p
    errors = p.js("return (window.__studio && window.__studio.errors) || []")
    assert not errors, errors


def _open(p: Page, hash_: str, ready: str, timeout: float = 20) -> None:
    """A fresh document at hash_, where the test needs one (a script installed for new
    documents, what a load reads, a clean page's timers); elsewhere tests change page by the
    router (``goto``), as a user's click does, without parsing every module again."""
    p.d.get("about:blank")
    p.d.get(f"{p.url}/{hash_}")
    p.wait(lambda: p.js(f"return !!document.querySelector({json.dumps(ready)})"), timeout, ready)


# ----------------------------------------------------------------------------- the run page


def test_run_page_loads_fast_outcome_first_and_small(page: Page, studio: dict[str, Any]) -> None:
    """Items 10 and 11: a finished paper-sized run: gzip, columnar downsampled metrics read
    once per chart width, every chart drawn once, the first screen's charts first; the load
    figures (Navigation Timing and when the first screen's and the last chart drew) are
    printed."""
    p = page
    rid = studio["ids"]["paper"]
    charts = [
        "unique",
        "return",
        "usage",
        "entropy",
        "latent-loss",
        "pretrain-loss",
        "remap-loss",
        "zstar",
    ]
    # when each chart first holds points, recorded by the document itself (tests/chromium.py)
    spy = p.d.execute_cdp_cmd("Page.addScriptToEvaluateOnNewDocument", {"source": DRAW_TIMES})
    try:
        # a warm cache, as a returning user has (plotly.min.js is cached for a day)
        _open(p, f"#/runs/{rid}", ".run-page")
        p.wait(lambda: p.points("unique") > 0, 30, "the first load")
        p.d.get("about:blank")
        p.d.get(f"{p.url}/#/runs/{rid}")
        p.wait(
            lambda: set(charts) <= set(p.js("return Object.keys(window.__drawn || {})")),
            45,
            "every chart drawn",
        )
    finally:
        p.d.execute_cdp_cmd(
            "Page.removeScriptToEvaluateOnNewDocument", {"identifier": spy["identifier"]}
        )
    time.sleep(0.3)  # a redraw or read after the last chart would show in the figures
    timing = p.js(LOAD_FIGURES)
    timing["renders"] = p.js(
        "return Object.fromEntries([...document.querySelectorAll('[data-chart]')]"
        ".map(e => [e.dataset.chart, Number(e.dataset.renders || 0)]))"
    )
    print(f"\nrun page of a finished paper-sized run: {json.dumps(timing)}")
    (SHOTS / "dash-timing.json").write_text(json.dumps(timing, indent=1))
    # a tenth of what the old page read (1.96 MB), compressed on the wire, in one read
    assert timing["metrics_requests"] == 1, timing
    assert timing["metrics_decoded_bytes"] < 700_000, timing
    assert timing["metrics_transfer_bytes"] < timing["metrics_decoded_bytes"], timing
    # nothing read twice (the run, its log and files were read again when the stream ended)
    assert timing["api_read_twice"] == [], timing
    # every chart drawn once: no redundant redraw when the run record or the experts arrive
    assert all(timing["renders"][c] == 1 for c in charts), timing["renders"]
    # the charts on the first screen come first. How fast is the bench's to say
    # (bench/bench_run_page_load.py): no wall-clock bound here, a loaded machine breaks any
    # (33 s were seen at a load average of 21)
    assert timing["first_view_charts"] >= 1, timing
    assert timing["first_view_ms"] <= timing["all_charts_ms"], timing
    # outcome first: the verdict card leads with the normalized score
    head = p.row_text(".verdict .verdict-head")
    assert head.startswith("Imitation succeeded: score 0.97"), head
    assert p.js("return document.querySelector('.verdict').dataset.verdict") == "ok"
    assert "finished" in p.row_text(".badge-slot") and "succeeded" not in p.row_text(".badge-slot")
    # progress label says what the bar shows (the whole run)
    assert "% of the run" in p.row_text(".progress-text") or "finished after" in p.row_text(
        ".progress-text"
    )
    # a finished run's empty chart says the run never logged it (this external run sent no
    # collapse signals); "Appears when latent policy learning starts" promised what cannot come
    empty = p.js(
        "const e = document.querySelector('#plot-signals')?.closest('.card')"
        "?.querySelector('.chart-empty'); return e && !e.hidden ? e.textContent : null"
    )
    assert empty == "Not logged by this run.", empty
    # charts: accessible names, legends below the plot (the toolbar never covers them),
    # whole hover names, no jargon
    info = p.js("""
        const el = document.querySelector('#plot-latent-loss');
        return {label: el.getAttribute('aria-label'), role: el.getAttribute('role'),
                legendY: el.layout.legend.y, namelength: el.layout.hoverlabel.namelength};""")
    assert info["role"] == "img" and "Latent learning losses" in info["label"], info
    assert info["legendY"] < 0 and info["namelength"] == -1, info
    assert "|Z| = |A|" not in p.row_text("body")
    # log scale ticks read as powers of ten, not SI prefixes
    p.click('input[aria-label="Log-scale losses"]')
    p.wait(
        lambda: (
            p.js("return document.querySelector('#plot-latent-loss').layout.yaxis.exponentformat")
            == "power"
        ),
        5,
        "power exponents on log axes",
    )
    p.shot("dash-run")


def test_random_level_run_is_never_green(page: Page, studio: dict[str, Any]) -> None:
    """Item 3: return -500 on Acrobot is a failed imitation, whatever the latent phase did."""
    p = page
    rid = studio["ids"]["acrobot"]
    goto(p, f"#/runs/{rid}", ".verdict-head")
    p.wait(lambda: p.row_text(".verdict-head").startswith("Imitation failed"), 10, "the verdict")
    assert p.js("return document.querySelector('.verdict').dataset.verdict") == "bad"
    assert "did not collapse" in p.row_text(".verdict-text")
    goto(p, "#/runs", f'tr[data-run-id="{rid}"]')
    cell = f'tr[data-run-id="{rid}"] td[data-col="collapse"] .flag'
    assert "flag-ok" not in p.find(cell).get_attribute("class")
    assert "flag-bad" in p.find(
        f'tr[data-run-id="{rid}"] td[data-col="outcome"] .flag'
    ).get_attribute("class")


def test_run_header_clock_smoothing_toasts_and_compare(page: Page, studio: dict[str, Any]) -> None:
    """Items 7 and 11: the "created ... ago" chip ticks, smoothing survives a reload and is
    in the URL, collapse toasts replace each other, Compare opens the picker with this run."""
    p = page
    rid = studio["ids"]["a"]
    goto(p, f"#/runs/{rid}", ".created-ago")
    # a trained vector run has no predicted-frames card (a pixel run's: test_browser_pixels.py)
    summary = "return document.querySelector('.summary')?.textContent || ''"
    p.wait(lambda: "Final return" in p.js(summary), 20, "the vector run's summary")
    assert p.js("return document.querySelector('.frames-card').hidden") is True
    # the page's own copy of the run, 10 min older: only a ticking clock shows "10 min ago"
    # (a re-render from the server's copy would show the real age)
    p.wait(
        lambda: p.js(
            "const r = window.__studio.page.run; r.created_at = Date.now() / 1000 - 600;"
            " return document.querySelector('.created-ago').textContent"
        ).endswith("10 min ago"),
        10,
        "the header's clock to tick",
    )
    p.js("""const s = document.querySelector('input[aria-label="EMA smoothing"]');
            s.value = '0.6'; s.dispatchEvent(new Event('input'));""")
    assert "smooth=0.6" in p.hash()
    p.d.get(f"{p.url}/#/runs/{rid}")
    p.wait(
        lambda: p.find('input[aria-label="EMA smoothing"]').get_attribute("value") == "0.6",
        10,
        "smoothing kept",
    )
    p.js("""return import('/js/ui.js').then(ui => {
        ui.notify('Run #1: collapse', 'error', {key: 'collapse-1'});
        ui.notify('Run #1: recovered', 'ok', {key: 'collapse-1'});
        ui.notify('Run #1: collapse again', 'error', {key: 'collapse-1'}); })""")
    toasts = p.js("return [...document.querySelectorAll('#toasts .toast')].map(t => t.textContent)")
    assert len([t for t in toasts if "Run #1" in t]) == 1, toasts
    p.click('[data-action="compare"]')
    p.wait(lambda: p.hash().startswith("#/runs?select="), 10, "the runs table to pick from")
    box = f'tr[data-run-id="{rid}"] input[type=checkbox]'
    p.wait(
        lambda: p.js(f"return document.querySelector({json.dumps(box)})?.checked"),
        10,
        "this run selected",
    )
    # reset for the other tests
    p.js("localStorage.removeItem('ilpoStudioSmoothing')")


# ----------------------------------------------------------------------------- runs table


def test_runs_table_clock_keeps_buttons_columns_names_tags(
    page: Page, studio: dict[str, Any]
) -> None:
    """Item 1 and the table: the clocks tick into their own cells (Cancel/Delete stay), chosen
    columns (a config field), a name and a tag set from the table, the list read once."""
    p = page
    api = studio["api"]
    script = p.d.execute_cdp_cmd("Page.addScriptToEvaluateOnNewDocument", {"source": FAST_TIMERS})
    studio["gate"].unlink()  # the running row waits at the gate, using no CPU
    try:
        # a running row, for Cancel and the elapsed clock
        slow = api.post(
            "/api/runs", json={**TINY_CONFIG, "seed": 5, "latent": {"epochs": 200}}
        ).json()["id"]
        _open(p, "#/runs", f'tr[data-run-id="{slow}"]')
        p.wait(
            lambda: api.get(f"/api/runs/{slow}").json()["status"] == "running",
            60,
            "the slow run to start",
        )
        lists = p.js(
            "return performance.getEntriesByType('resource')"
            ".filter(r => r.name.includes('/api/runs?limit=500')).length"
        )
        assert lists == 1, f"the list was read {lists} times on load"
        time.sleep(1.5)  # several ticks of the (sped-up) clocks
        done = studio["ids"]["a"]
        row = p.js(f"""const r = document.querySelector('tr[data-run-id="{done}"]');
            return {{del: !!r.querySelector('[data-action=delete]'),
                     created: r.querySelector('td[data-col=created_at]').textContent}};""")
        assert row["del"] and "ago" in row["created"], row
        p.wait(
            lambda: p.js(f"""const r = document.querySelector('tr[data-run-id="{slow}"]');
                return r && !!r.querySelector('[data-action=cancel]')
                  && /\\d/.test(r.querySelector('td[data-col=elapsed]').textContent);"""),
            10,
            "Cancel and a ticking elapsed time on the running row",
        )
        # Cancel asks first: dismissed, nothing happens; accepted, the run stops
        p.js("window.confirm = () => false")
        p.click(f'tr[data-run-id="{slow}"] [data-action=cancel]')
        time.sleep(0.3)
        assert not api.get(f"/api/runs/{slow}").json()["cancel_requested"]
        p.js("window.confirm = () => true")
        p.click(f'tr[data-run-id="{slow}"] [data-action=cancel]')
        p.wait(
            lambda: api.get(f"/api/runs/{slow}").json()["cancel_requested"], 10, "cancel requested"
        )
    finally:
        studio["gate"].touch()
        p.d.execute_cdp_cmd(
            "Page.removeScriptToEvaluateOnNewDocument", {"identifier": script["identifier"]}
        )
    # chosen columns: a config field, kept in the URL
    p.click('[data-action="columns"]')
    p.wait(lambda: p.finds('[data-col-option="config:latent.epochs"]'), 5, "config fields offered")
    p.click('[data-col-option="config:latent.epochs"]')
    assert "config:latent.epochs" in p.hash()
    c = studio["ids"]["c"]
    assert p.row_text(f'tr[data-run-id="{c}"] td[data-col="config:latent.epochs"]') == "1"
    # name and tags from the table; the search finds the tag
    p.js("window.__studio.page.state.selected.clear()")
    p.click(f'tr[data-run-id="{c}"] [data-action=label]')
    name = p.wait(lambda: p.find("input[name=run-name]"), 5, "the label dialog")
    name.clear()
    name.send_keys("reduced-latent")
    p.find("input[name=run-tags]").send_keys("budget, sweep-ready")
    p.find(".modal button[type=submit]").click()
    p.wait(lambda: "sweep-ready" in p.row_text(f'tr[data-run-id="{c}"]'), 10, "the tag in the row")
    assert api.get(f"/api/runs/{c}").json()["tags"] == ["budget", "sweep-ready"]
    search = p.find('input[aria-label="Search runs"]')
    search.send_keys("sweep-ready")
    p.wait(lambda: len(p.finds("tbody tr[data-run-id]")) == 1, 5, "the search by tag")
    search.clear()
    search.send_keys(" ")
    p.shot("dash-runs-table")
    p.click('[data-action="columns"]')  # closes the picker
    p.js("localStorage.removeItem('ilpoStudioRunColumns')")


# ----------------------------------------------------------------------------- new run


def test_start_run_click_after_editing_a_budget_lands(page: Page, studio: dict[str, Any]) -> None:
    """Item 2: the first real mouse click on Start run, right after typing into a budget
    field, starts the run (the focused field's help no longer moves the button)."""
    from selenium.webdriver.common.action_chains import ActionChains

    p = page
    api = studio["api"]
    before = api.get("/api/runs").json()["total"]
    _open(p, "#/new", "#run-form [data-field='remap.steps']")
    p.click("details.advanced > summary")
    for field, value in TINY.items():
        p.set_input(f"f-{field}", value)
    el = p.by_id("f-latent.epochs")
    p.js("arguments[0].scrollIntoView({block: 'center'})", el)
    el.clear()
    el.send_keys("3")  # focused: its help is visible now
    btn = p.find('[data-action="submit-run"]')
    p.js("arguments[0].scrollIntoView({block: 'center'})", btn)
    ActionChains(p.d).move_to_element(btn).click().perform()
    started = p.wait(
        lambda: re.fullmatch(r"#/runs/(\d+)", p.hash()), 15, "the run started by one click"
    )
    assert api.get("/api/runs").json()["total"] == before + 1
    api.post(f"/api/runs/{started.group(1)}/cancel")


def test_form_shows_every_error_at_once(page: Page, studio: dict[str, Any]) -> None:
    """Item 5: a bad seed, |Z| = 1 and an emptied budget field: three errors together, and
    nothing is started."""
    p = page
    api = studio["api"]
    before = api.get("/api/runs").json()["total"]
    goto(p, "#/new", "#run-form [data-field='remap.steps']")
    p.set_input("f-seed", "x")
    p.select("f-latents-mode", "custom")
    p.set_input("f-latents-n", "1")
    p.by_id("f-latent.epochs").clear()
    p.click('[data-action="submit-run"]')
    p.wait(lambda: p.find('[data-error-for="latents"]').text, 10, "the server's |Z| error")
    assert "not a seed" in p.find('[data-error-for="seed"]').text
    assert "between 2 and 256" in p.find('[data-error-for="latents"]').text
    assert "enter a number" in p.find('[data-error-for="latent.epochs"]').text
    assert api.get("/api/runs").json()["total"] == before
    p.shot("dash-new-run-errors", full=False)


# ----------------------------------------------------------------------------- compare


def test_compare_one_env_per_axis_seeds_diff_smoothing_x_export(
    page: Page, studio: dict[str, Any]
) -> None:
    """Item 4: CartPole and MountainCar on their own axes with their reference lines, two
    seed-0 runs counted as one seed, the config diff, smoothing, x axis, CSV export."""
    p = page
    ids = studio["ids"]
    wanted = [ids["a"], ids["b"], ids["c"], ids["mc"]]
    goto(p, f"#/compare?ids={','.join(map(str, wanted))}", ".compare-env")
    p.wait(lambda: len(p.finds(".compare-env")) == 2, 15, "one section per environment")
    envs = p.js("return [...document.querySelectorAll('.compare-env')].map(e => e.dataset.env)")
    assert envs == ["CartPole-v1", "MountainCar-v0"], envs
    cp = "[data-chart=cmp-mean][data-env='CartPole-v1']"
    p.wait(
        lambda: p.js(f"return Number(document.querySelector({json.dumps(cp)}).dataset.points)") > 0,
        15,
        "CartPole curves",
    )
    assert p.js(f"return Number(document.querySelector({json.dumps(cp)}).dataset.refs)") >= 2
    rows = p.js("""return [...document.querySelectorAll('.groups-table tbody tr')]
        .map(r => [...r.children].map(c => c.textContent))""")
    cart = [r for r in rows if r[0] == "CartPole-v1"]
    # like for like: a and b (seed 0 twice: one seed), c on its own (another latent.epochs)
    assert len(cart) == 2 and cart[0][3] == "1 (2 runs)", rows
    diff = p.js(
        "return [...document.querySelectorAll('.diff-table tbody tr')].map(r => r.dataset.path)"
    )
    assert "latent.epochs" in diff and "env" in diff, diff
    assert "Reduced budgets" in p.row_text("[data-card='config-diff']")
    # x axis and smoothing, in the URL
    p.js("""const s = document.querySelector('select[name=x]'); s.value = 'total';
            s.dispatchEvent(new Event('change'));""")
    p.wait(
        lambda: (
            "demonstrations"
            in p.js(f"return document.querySelector({json.dumps(cp)}).layout.xaxis.title.text")
        ),
        5,
        "the x axis",
    )
    p.js("""const s = document.querySelector('input[name=smooth]'); s.value = '0.5';
            s.dispatchEvent(new Event('input'));""")
    assert "x=total" in p.hash() and "smooth=0.5" in p.hash()
    # group by a config field
    p.js("""const s = document.querySelector('select[name=group]'); s.value = 'latent.epochs';
            s.dispatchEvent(new Event('change'));""")
    p.wait(lambda: "latent.epochs = 1" in p.row_text(".groups-table"), 5, "groups by latent.epochs")
    # the CSV is what the page draws
    p.click('[data-action="export-csv"]')
    csv = p.wait(lambda: p.js("return window.__studio.page.lastCsv"), 5, "the CSV")
    lines = csv.strip().split("\r\n")
    assert lines[0] == "env,group,run,seed,x,y,std,n" and len(lines) > 5
    assert any(line.startswith("MountainCar-v0,") for line in lines)
    p.js("localStorage.removeItem('ilpoStudioCompareSmoothing')")
    p.shot("dash-compare")


# ----------------------------------------------------------------------------- analysis


def test_analysis_lane_form_link_and_table1_reasons(page: Page, studio: dict[str, Any]) -> None:
    """Items 6, 7 and 8: an analysis starts while both run slots are busy, its page never
    says queued and running at once; "Start ILPO-MP with k" opens the filled form; Table 1
    says why its values differ from the paper's."""
    p = page
    api = studio["api"]
    studio["gate"].unlink()  # the training runs hold both slots, waiting at the gate
    busy = [
        api.post("/api/runs", json={**TINY_CONFIG, "seed": s, "latent": {"epochs": 200}}).json()[
            "id"
        ]
        for s in (7, 8, 9)
    ]
    try:
        job = api.post(
            "/api/analyses", json={"recording": {"env": "CartPole-v1", "size": 600}}
        ).json()
        goto(p, f"#/analyses/{job['id']}", ".analysis-page")
        seen_running_while_queued = False
        ran_beside_queued_run = False
        deadline = time.monotonic() + 120
        while True:
            state = p.js("""return [document.querySelector('.badge-slot .badge')?.dataset.status,
                                     document.querySelector('.waiting')?.textContent || '',
                                     !!document.querySelector('[data-chart=selection]')]""")
            if state[0] == "queued" and "is running" in state[1]:
                seen_running_while_queued = True
            a = api.get(f"/api/analyses/{job['id']}").json()["status"]
            third = api.get(f"/api/runs/{busy[2]}").json()["status"]
            if a in ("running", "succeeded") and third == "queued":
                ran_beside_queued_run = True
            if state[2]:
                break
            assert time.monotonic() < deadline, f"the analysis did not finish: {state}"
            time.sleep(0.2)
        assert not seen_running_while_queued
        assert ran_beside_queued_run, "the analysis waited behind the training runs"
    finally:
        for i in busy:
            api.post(f"/api/runs/{i}/cancel")
        studio["gate"].touch()
    p.wait(lambda: p.points("selection") >= 5, 20, "the selection curve")
    why = p.row_text(".table1-why")
    assert "Why the values differ" in why and "600 samples" in why, why
    p.shot("dash-analysis")
    total = api.get("/api/runs").json()["total"]
    p.click('[data-action="start-ilpo-mp"]')
    p.wait(lambda: p.hash().startswith("#/new") and p.finds("#f-latents-n"), 10, "the form")
    assert api.get("/api/runs").json()["total"] == total, "the link must not start a run"
    k = p.wait(lambda: p.by_id("f-latents-n").get_attribute("value"), 10, "|Z| prefilled")
    assert int(k) >= 2


# ----------------------------------------------------------------------------- phone, contrast


def test_phone_width_contrast(page: Page, studio: dict[str, Any]) -> None:
    """Item 9 and the green's contrast: at 390x844 no page is wider than the screen, the nav
    folds into a menu, the health indicator is on screen; status greens pass WCAG AA."""
    p = page
    ids = studio["ids"]
    p.d.set_window_size(390, 844)
    try:
        for hash_, ready in [
            ("#/runs", "tbody tr[data-run-id]"),
            (f"#/runs/{ids['a']}", ".verdict-head"),
            (f"#/compare?ids={ids['a']},{ids['mc']}", ".compare-env"),
            ("#/new", "#run-form"),
            ("#/datasets", ".datasets-table"),
        ]:
            goto(p, hash_, ready)
            time.sleep(0.4)
            width = p.js("return [document.documentElement.scrollWidth, window.innerWidth]")
            assert width[0] <= width[1] + 1, (
                f"{hash_} is {width[0]} px wide on a {width[1]} px screen"
            )
            health = p.js(
                "const r = document.getElementById('health').getBoundingClientRect();"
                " return [r.left, r.right, r.width]"
            )
            assert health[2] > 0 and health[0] >= 0 and health[1] <= width[1] + 1, (hash_, health)
            if hash_ == "#/runs":
                p.shot("dash-phone-runs", full=False)
        assert not p.find(".mainnav a[data-nav=compare]").is_displayed()
        p.click("#nav-toggle")
        assert p.find(".mainnav a[data-nav=compare]").is_displayed()
        p.click(".mainnav a[data-nav=compare]")
        p.wait(
            lambda: not p.find(".mainnav a[data-nav=runs]").is_displayed(), 5, "the menu to close"
        )
    finally:
        p.d.set_window_size(WIDTH, HEIGHT)
    goto(p, "#/runs", "tbody tr[data-run-id]")
    ratios = p.js("""
        const lum = (c) => { const [r, g, b] = c.match(/\\d+/g).slice(0, 3).map(Number).map(v => {
            v /= 255; return v <= 0.03928 ? v / 12.92 : ((v + 0.055) / 1.055) ** 2.4; });
          return 0.2126 * r + 0.7152 * g + 0.0722 * b; };
        const ratio = (el) => { const s = getComputedStyle(el);
          const a = lum(s.color), b = lum(s.backgroundColor);
          return (Math.max(a, b) + 0.05) / (Math.min(a, b) + 0.05); };
        return [...document.querySelectorAll('.badge-succeeded, .flag-ok')].map(ratio);""")
    assert ratios and min(ratios) >= 4.5, ratios

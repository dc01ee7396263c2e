"""The seed-level results of a sweep in a real headless Chromium against a real ``ilpo serve``.

A CartPole sweep of two groups (ILPO and ILPO-MP, deterministic expert, two seeds each; one
worker, so the ILPO group trains first and ILPO-MP's after it, held at a gate until the test
has seen the first group's seeds): while ILPO-MP waits, the per-seed strip plot and the
performance profiles already show ILPO's two seeds; when the sweep is done they show all
four, the IQM table its intervals and the probability-of-improvement matrix its cells, as
``GET /api/sweeps/{id}`` computes them. Compare, opened from the sweep, draws the same seeds.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
from test_browser import Page, _serve

pytestmark = [pytest.mark.browser, pytest.mark.timeout(360)]

SWEEP = {
    "env": "CartPole-v1",
    "methods": ["ilpo", "ilpo-mp"],
    "experts": ["deterministic"],
    "seeds": 2,
    "remaps": 1,
    # One worker trains the groups in turn (the server fixture); the ILPO-MP group waits at
    # the gate until the test opens it. The strip plot and the statistics read final returns,
    # not the eval curve: one evaluation mid-budget.
    "run": {
        "dataset_size": 600,
        "pretrain": {"epochs": 2},
        "latent": {"epochs": 4},
        "remap": {"steps": 120, "eval_every": 60, "final_episodes": 1},
        "log_every": 5,
    },
}


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[str, Path]]:
    # One worker, the groups one after the other, and the second one held at a gate (tests/
    # gated_pipeline.py) until the page has shown the first group's seeds: on a loaded machine
    # the whole sweep once ended before the page had loaded, and a timing cannot show "live".
    root = Path(tmp_path_factory.mktemp("seed-stats"))
    gate = root / "gate"
    env = {
        "ILPO_STUDIO_GROUP": "gated_pipeline:gated_group",
        "ILPO_TEST_GATE": str(gate),
        "ILPO_TEST_GATED_METHOD": "ilpo-mp",
    }
    with _serve(root, env_extra=env, max_workers=1) as url:
        try:
            yield url, gate
        finally:
            gate.touch()  # a failed test must not leave the held group waiting
            # a failed test must not leave its sweep's group workers training (they outlive
            # the server by design, and _serve's cleanup stops runs, not groups)
            with contextlib.suppress(httpx.HTTPError, ValueError, KeyError):
                for s in httpx.get(f"{url}/api/sweeps", timeout=10).json()["items"]:
                    if s["status"] in ("queued", "running"):
                        httpx.post(f"{url}/api/sweeps/{s['id']}/cancel", timeout=30)


def seeds(p: Page, chart: str) -> int:
    return int(
        p.js(
            "const e = document.querySelector(`[data-chart='${arguments[0]}']`);"
            "return e ? Number(e.dataset.seeds) : -1;",
            chart,
        )
    )


def test_strip_plot_and_profile_gain_seeds_live(server: tuple[str, Path], browser: Any) -> None:
    url, gate = server
    created = httpx.post(f"{url}/api/sweeps", json=SWEEP, timeout=30)
    assert created.status_code in (200, 201, 202), created.text
    sweep_id = created.json()["id"]
    p = Page(browser, url)
    p.d.get(f"{url}/#/sweeps/{sweep_id}")
    p.wait(lambda: p.js("return window.__studio.page && window.__studio.page.name") == "sweep",
           20, "the sweep page")  # fmt: skip
    # none done yet, or the first group's two when the page loaded slowly (seen at load 17);
    # the other group is held at the gate, so never all four
    assert seeds(p, "seed-strip") in (0, 2) and seeds(p, "seed-profile") in (0, 2)

    status = lambda: p.js("return window.__studio.page.sweep.status")  # noqa: E731
    # the ILPO group done, ILPO-MP waiting: its two seeds are drawn already
    p.wait(lambda: seeds(p, "seed-strip") == 2 and seeds(p, "seed-profile") == 2, 240,
           "the strip plot and profiles to show the first group's seeds")  # fmt: skip
    assert status() == "running"
    assert "2" in p.row_text(".seed-stats-table [data-group='ilpo-deterministic']")
    assert "Needs two groups" in p.find(".poi-matrix").text
    p.shot("seed-stats-running")
    gate.touch()  # the page must now gain the other group's seeds live
    p.wait(lambda: status() == "succeeded", 240, "the sweep to succeed")
    p.wait(lambda: seeds(p, "seed-strip") == 4 and seeds(p, "seed-profile") == 4, 30,
           "every seed in the strip plot and the profiles")  # fmt: skip

    api = httpx.get(f"{url}/api/sweeps/{sweep_id}").json()
    ilpo = next(g for g in api["groups"] if g["group"] == "ilpo-deterministic")
    assert ilpo["returns"]["n"] == 2 and len(ilpo["returns"]["values"]) == 2
    assert ilpo["returns"]["iqm"]["ci95"] is not None
    (pair,) = api["comparisons"]
    assert (pair["a"], pair["b"]) == ("ilpo-deterministic", "ilpo-mp-deterministic")
    # read in one script each: the matrix re-renders as the sweep's last updates arrive
    cell = p.row_text("[data-poi='ilpo-deterministic|ilpo-mp-deterministic']")
    assert cell.startswith(f"{pair['improvement']['value']:.2f}")
    mirror = p.row_text("[data-poi='ilpo-mp-deterministic|ilpo-deterministic']")
    assert mirror.startswith(f"{1 - pair['improvement']['value']:.2f}")
    row = p.row_text(".seed-stats-table [data-group='ilpo-deterministic']")
    assert row.count("[") == 3, row  # mean, IQM and normalized IQM, each with its interval
    p.shot("seed-stats-done")

    # Compare, opened from the sweep, computes the same seeds' statistics itself
    p.click("#sweep-compare")
    p.wait(lambda: p.js("return window.__studio.page && window.__studio.page.name") == "compare",
           20, "the compare page")  # fmt: skip
    p.wait(lambda: seeds(p, "seed-strip") == 4, 30, "the seeds on Compare")
    assert p.finds(".poi-table [data-poi]")
    errors = p.js("return window.__studio.errors")
    assert errors == [], errors

"""The sweep pages in a real headless Chromium against a real ``ilpo serve``.

The sweep form refuses zero seeds next to the field (a server 422), then starts a tiny
CartPole sweep (ILPO, deterministic expert, two seeds in one group); on the sweep's page the
aggregated unique-latent and return curves gain points over SSE while the sweep runs, the
table ends with the final returns, references and "k of 2 seeds collapsed", and the compare
page opens the sweep's members.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest
from test_browser import Page, _serve

pytestmark = [pytest.mark.browser, pytest.mark.timeout(300)]

BUDGETS = {
    "sw-dataset-size": "600",
    "sw-latent-epochs": "6",
    "sw-remap-steps": "150",
    "sw-remap-eval-every": "30",
    "sw-remap-final-episodes": "1",
    "sw-log-every": "5",
}


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    with _serve(tmp_path_factory.mktemp("sweep-dashboard")) as url:
        yield url


def test_sweep_form_page_live_curves_and_compare(server: str, browser: Any) -> None:
    p = Page(browser, server)
    p.d.get(f"{server}/#/sweeps/new")
    p.wait(lambda: p.js("return window.__studio.page && window.__studio.page.name") == "new-sweep",
           20, "the sweep form")  # fmt: skip
    # only ILPO from the deterministic expert
    for box in ("sw-method-ilpo-mp", "sw-expert-noisy"):
        if p.by_id(box).is_selected():
            p.click(f"#{box}")
    for field, value in BUDGETS.items():
        p.set_input(field, value)
    p.set_input("sw-remaps", "1")
    p.set_input("sw-seeds", "0")
    p.click("#sw-submit")
    p.wait(lambda: "seeds" in p.row_text("[data-field='sw-seeds'] .field-error"), 15,
           "the 422 next to the seeds field")  # fmt: skip
    assert p.hash() == "#/sweeps/new"
    p.set_input("sw-seeds", "2")
    p.click("#sw-submit")
    p.wait(lambda: p.hash().startswith("#/sweeps/") and p.hash() != "#/sweeps/new", 15,
           "the sweep page")  # fmt: skip
    sweep_id = int(p.hash().split("/")[-1])
    p.wait(lambda: p.js("return window.__studio.page && window.__studio.page.name") == "sweep",
           20, "the sweep page to render")  # fmt: skip

    status = lambda: p.js("return window.__studio.page.sweep.status")  # noqa: E731
    first = p.wait(lambda: status() == "running" and p.points("sweep-unique") > 0 and
                   p.points("sweep-unique"), 180, "unique-latent points while running")  # fmt: skip
    grown = p.wait(
        lambda: (n := p.points("sweep-unique")) > first and status() != "succeeded" and n,
        180, "the aggregated curve to gain points live",
    )  # fmt: skip
    assert grown > first
    assert p.js("return window.__studio.page.stats.metrics") > 0  # points arrived over SSE
    p.shot("sweep-running")
    p.wait(lambda: status() == "succeeded", 240, "the sweep to succeed")
    p.wait(lambda: p.points("sweep-return") > 0, 30, "the return curves")
    row = p.row_text("[data-group='ilpo-deterministic']")
    p.wait(lambda: "2/2" in p.row_text("[data-group='ilpo-deterministic']"), 15, "2 of 2 done")
    row = p.row_text("[data-group='ilpo-deterministic']")
    assert "of 2 seeds collapsed" in row
    assert len(p.finds(".sweep-members tbody tr")) == 2
    p.shot("sweep-done")
    # the compare page opens the sweep's members
    p.click("#sweep-compare")
    p.wait(lambda: p.js("return window.__studio.page && window.__studio.page.name") == "compare",
           20, "the compare page")  # fmt: skip
    assert len(p.js("return window.__studio.page.ids")) == 2
    assert p.hash() == f"#/compare?sweep={sweep_id}"
    p.d.get(f"{server}/#/sweeps")
    p.wait(lambda: p.finds(f"[data-sweep-id='{sweep_id}']"), 15, "the sweeps list")
    assert p.js("return window.__studio.errors") == []

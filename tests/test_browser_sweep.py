"""The sweep pages in a real headless Chromium against a real ``ilpo serve``.

The sweep form refuses zero seeds next to the field (a server 422), then starts a tiny
CartPole sweep (ILPO, deterministic expert, two seeds in one group); on the sweep's page the
aggregated unique-latent and return curves gain points over SSE while the sweep runs, the
table ends with the final returns, references and "k of 2 seeds collapsed", and the compare
page opens the sweep's members. The Paper page then shows a reproduction whose C1 sweep has
the config of a service sweep (linked to its page) and C2's only a committed result (drawn
on the Paper page itself).
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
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
def reproduction_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("paper") / "reproduction.json"


@pytest.fixture(scope="module")
def hold(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Created by the test once the page shows the sweep's first points: until then its group
    waits at latent step 20 (tests/gated_pipeline.py), so a fast group on a busy machine cannot
    finish before the page has drawn it training."""
    return tmp_path_factory.mktemp("hold") / "open"


@pytest.fixture(scope="module")
def server(
    tmp_path_factory: pytest.TempPathFactory, reproduction_file: Path, hold: Path
) -> Iterator[str]:
    os.environ["ILPO_STUDIO_REPRODUCTION_FILE"] = str(reproduction_file)  # read by _serve
    from gated_pipeline import hold_env

    env = {"ILPO_STUDIO_GROUP": "gated_pipeline:gated_group", **hold_env(hold, "latent", 20)}
    try:
        with _serve(tmp_path_factory.mktemp("sweep-dashboard"), env_extra=env) as url:
            yield url
    finally:
        hold.touch()  # a failed test must not leave a held group waiting
        os.environ.pop("ILPO_STUDIO_REPRODUCTION_FILE", None)


def test_sweep_form_page_live_curves_and_compare(server: str, browser: Any, hold: Path) -> None:
    p = Page(browser, server)
    p.d.get(f"{server}/#/sweeps/new")
    p.wait(lambda: p.js("return window.__studio.page && window.__studio.page.name") == "new-sweep",
           20, "the sweep form")  # fmt: skip
    # the fields come with the form's defaults (a fetch): on a loaded machine after the page
    p.wait(lambda: p.finds("#sw-method-ilpo-mp") and p.finds("#sw-submit"), 30, "the fields")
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
    hold.touch()  # the group trains on: its next points must reach the page live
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
    errors = p.js("return window.__studio.errors")
    assert errors == [], errors


def test_paper_page_links_claims_to_sweeps(
    server: str, browser: Any, reproduction_file: Path
) -> None:
    from ilpo.paper.claims import (
        CLAIMS,
        PROTOCOLS,
        Evidence,
        GroupNumbers,
        Reproduction,
        SweepRef,
        env_sweep,
        judge,
    )  # fmt: skip
    from ilpo.sweeps.runner import Band, SweepConfig

    sweeps = httpx.get(f"{server}/api/sweeps").json()["items"]
    if not sweeps:  # run alone: a sweep to link to (it need not finish)
        body = {"env": "CartPole-v1", "methods": ["ilpo"], "experts": ["deterministic"],
                "seeds": 1, "remaps": 1, "run": {"dataset_size": 400}}  # fmt: skip
        sweeps = [httpx.post(f"{server}/api/sweeps", json=body).json()]
    sweep_id = sweeps[0]["id"]
    config = SweepConfig.model_validate(
        httpx.get(f"{server}/api/sweeps/{sweep_id}").json()["config"]
    )
    live = SweepRef(key="quick-cartpole-v1", env=config.env, protocol="quick",
                    path="experiments/results/quick-cartpole-v1", config=config, finished=0,
                    members=2)  # fmt: skip
    mc = env_sweep("MountainCar-v0", PROTOCOLS["paper"])
    group = GroupNumbers(env=mc.env, group="ilpo-deterministic", method="ilpo",
                         expert="deterministic", finished=2, seeds=12, mean=-195.0, std=5.0,
                         ci95=(-240.0, -150.0), normalized_score=0.05, seeds_collapsed=2,
                         expert_return=-107.0, random_return=-200.0)  # fmt: skip
    band = Band(steps=[0, 50, 100], mean=[-200.0, -198.0, -195.0], std=[0.0, 2.0, 5.0], n=[2, 2, 2])
    unique = Band(steps=[10, 20, 30, 40], mean=[3.0, 2.0, 1.0, 1.0], std=[0.0] * 4, n=[2] * 4)
    committed = SweepRef(key="mountaincar-protocol", env=mc.env, protocol="paper",
                         path="experiments/results/mountaincar-protocol", config=mc, finished=2,
                         members=72, groups=[group], return_curves={"ilpo-deterministic": band},
                         unique_latents={"ilpo-deterministic": unique})  # fmt: skip
    keys = {"C1": [live.key], "C2": [committed.key]}
    claims = [judge(c, Evidence({}), None, keys.get(c.id, [])) for c in CLAIMS]
    from ilpo.paper.ablation import Ablation, AblationRow, FactorRun
    from ilpo.stats import Estimate

    row = AblationRow(factor="obs", setting="--observation expert", group="ilpo-deterministic",
                      finished=4, seeds=4, final_return=-130.6, baseline_return=-193.5,
                      change=Estimate(value=62.9, ci95=(30.2, 82.9)), welch_p=0.027,
                      verdicts={"C2": "not reproduced"})  # fmt: skip
    ablation = Ablation(env="MountainCar-v0", baseline="the protocol", screening="4 x 5",
                        claims=["C2"], baseline_verdicts={"C2": "partly"},
                        factors=[FactorRun(name="obs", setting="--observation expert",
                                           protocol="12 seeds x 25 remaps",
                                           verdicts={"C2": "reproduced"}),
                                 FactorRun(name="later", setting="--remap.protocol original")],
                        rows=[row], favoured="obs",
                        as_likely_run={"C2": "reproduced"},
                        as_likely_reasons={"C2": "ILPO-MP above a collapsed ILPO"})  # fmt: skip
    rep = Reproduction(command="test", protocols={"quick": "test"}, claims=claims,
                       sweeps=[live, committed], ablation=ablation)  # fmt: skip
    reproduction_file.write_text(rep.model_dump_json())

    p = Page(browser, server)
    p.d.get(f"{server}/#/paper")
    p.wait(lambda: p.js("return window.__studio.page && window.__studio.page.name") == "paper",
           20, "the Paper page")  # fmt: skip
    assert len(p.finds(".paper-claims tbody tr")) == 10
    assert "not run" in p.row_text("[data-claim='C1']")
    assert (
        p.find("[data-claim='C1'] a.paper-sweep-link")
        .get_attribute("href")
        .endswith(f"#/sweeps/{sweep_id}")
    )
    assert len(p.finds(".paper-table1 tbody tr")) == 5  # Table 1 beside the paper's values
    # the factor ablation (issue 27): each group's change and verdicts, the factors not run yet
    done = p.row_text(".paper-ablation [data-factor='obs']")
    assert "+62.9 [+30.2, +82.9]" in done and "partly → not reproduced" in done, done
    assert "(12 seeds x 25 remaps)" in done
    # each claim as written and as most likely run (the favoured setup), side by side
    likely = p.find("[data-claim='C2'] .paper-likely .verdict-chip")
    assert likely.text == "reproduced" and likely.get_attribute("data-verdict") != "none"
    assert p.find("[data-claim='C1'] .paper-likely").text == "–"
    # with what its check read on that setup
    why = p.find("[data-claim='C2'] .paper-likely .paper-likely-why")
    assert why.text == "ILPO-MP above a collapsed ILPO"
    whole = p.row_text(".paper-ablation [data-factor='obs'][data-group='all']")  # the setup
    assert "all 1 groups" in whole and "partly → reproduced" in whole, whole
    assert "not run yet" in p.row_text(".paper-ablation [data-factor='later']")
    assert "0.003" in p.row_text(".paper-table1 [data-env='CartPole-v1']")
    p.click("[data-claim='C2'] a.paper-sweep-link")  # a committed result: drawn on this page
    p.wait(lambda: p.hash() == "#/paper?sweep=mountaincar-protocol", 10, "the committed sweep")
    p.wait(lambda: p.finds("#paper-sweep-mountaincar-protocol.highlight"), 10, "its section")
    p.wait(lambda: p.points("paper-return-mountaincar-protocol") == 3, 10, "its return curve")
    # and its collapse: unique latent actions per batch falling to 1 (Fig. 1b)
    p.wait(lambda: p.points("paper-unique-mountaincar-protocol") == 4, 10, "its unique latents")
    assert "No unique-latent curves yet." in p.find("#paper-sweep-quick-cartpole-v1").text
    assert "-195" in p.row_text(
        "#paper-sweep-mountaincar-protocol [data-group='ilpo-deterministic']"
    )
    p.shot("paper")
    p.click(f"[data-claim='C1'] a[data-sweep-id='{sweep_id}']")
    p.wait(lambda: p.js("return window.__studio.page && window.__studio.page.name") == "sweep",
           20, "the linked sweep page")  # fmt: skip
    assert p.js("return window.__studio.errors") == []

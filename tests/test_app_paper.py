"""/api/paper: the reproduction data, with each sweep linked to the service's sweep of the
same config (its name aside) when there is one."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from app_fixtures import *  # noqa: F403
from app_fixtures import FakeExecutor, make_settings
from fastapi.testclient import TestClient

from app.main import create_app
from ilpo.paper.claims import (
    CLAIMS,
    Evidence,
    Reproduction,
    SweepRef,
    judge,
    render_figures,
    render_markdown,
)
from ilpo.sweeps.runner import SweepConfig
from ilpo.testing import TINY_BUDGETS

BODY: dict[str, Any] = {
    "env": "CartPole-v1",
    "methods": ["ilpo"],
    "experts": ["deterministic"],
    "seeds": 1,
    "remaps": 1,
    "run": TINY_BUDGETS,
}


def reproduction(config: SweepConfig) -> Reproduction:
    ref = SweepRef(key="tiny-cartpole-v1", env=config.env, protocol="tiny",
                   path="experiments/results/tiny-cartpole-v1", config=config, finished=0,
                   members=1)  # fmt: skip
    claims = [judge(c, Evidence({}), None, [ref.key] if c.id == "C1" else []) for c in CLAIMS]
    return Reproduction(command="test", protocols={}, claims=claims, sweeps=[ref])


def test_paper_serves_the_reproduction_and_links_the_matching_sweep(tmp_path: Path) -> None:
    data = tmp_path / "reproduction.json"
    settings = make_settings(tmp_path, reproduction_file=data)
    with TestClient(create_app(settings, FakeExecutor())) as client:
        missing = client.get("/api/paper")
        assert missing.status_code == 404 and "reproduce.py" in missing.json()["detail"]

        rep = reproduction(SweepConfig.model_validate(BODY))
        data.write_text(rep.model_dump_json())
        page = client.get("/api/paper").json()
        assert [c["id"] for c in page["reproduction"]["claims"]] == [c.id for c in CLAIMS]
        assert {c["verdict"] for c in page["reproduction"]["claims"]} == {"not run"}
        assert page["sweeps"] == [
            {"key": "tiny-cartpole-v1", "env": "CartPole-v1", "protocol": "tiny",
             "path": "experiments/results/tiny-cartpole-v1", "sweep_id": None}
        ]  # fmt: skip

        other = client.post("/api/sweeps", json={**BODY, "seeds": 2})  # another config
        same = client.post("/api/sweeps", json={**BODY, "name": "mine"})  # the same, named
        assert other.status_code == 201 and same.status_code == 201
        resp = client.get("/api/paper")
        page = resp.json()
        assert page["sweeps"][0]["sweep_id"] == same.json()["id"]
        assert page["source"] == data.name  # not the install path (issue 30)
        assert str(tmp_path) not in resp.text

        data.write_text("{}")  # not reproduction data: a clear 404, never a 500
        assert client.get("/api/paper").status_code == 404


def test_the_shipped_reproduction_is_the_report() -> None:
    """The data a fresh checkout serves reads, and REPRODUCTION.md is rendered from it."""
    from ilpo.paper.claims import REPRODUCTION_JSON, read_reproduction

    rep = read_reproduction(REPRODUCTION_JSON)
    assert [c.id for c in rep.claims] == [c.id for c in CLAIMS]
    root = Path(__file__).resolve().parents[1]
    assert (root / "REPRODUCTION.md").read_text() == render_markdown(rep)
    figures = render_figures(rep)
    assert len(figures) == 2 * len(rep.sweeps)
    for name, svg in figures.items():  # every figure the report links, as its data draws it
        assert f"({name})" in (root / "REPRODUCTION.md").read_text()
        assert (root / name).read_text() == svg, f"{name} is stale: run reproduce.py --report-only"

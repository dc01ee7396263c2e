"""GET /api/analyses/return-vs-k: the shipped measured return against k (issue 15)."""

from __future__ import annotations

import pytest
from app_fixtures import *  # noqa: F403
from fastapi.testclient import TestClient

from ilpo.diagnostics.kcriteria import CRITERIA, DEFAULT_CRITERION
from ilpo.diagnostics.return_vs_k import ReturnVsKTable, load_return_vs_k


def test_return_vs_k_serves_the_shipped_table(client: TestClient) -> None:
    # Given the table the package ships (experiments/k_selection.py writes it)
    shipped = load_return_vs_k()
    assert shipped is not None and shipped.entries
    # When it is read through the API (a literal path beside /api/analyses/{id})
    resp = client.get("/api/analyses/return-vs-k")
    assert resp.status_code == 200
    # Then it is the same table, in the shared model, with its protocol stated
    table = ReturnVsKTable.model_validate(resp.json())
    assert table == shipped and table.winner in CRITERIA
    first = table.entries[0]
    assert "seeds" in first.protocol and first.points and all(p.seeds >= 1 for p in first.points)
    # and the filters select one (env, expert), or nothing
    one = client.get("/api/analyses/return-vs-k", params={"env": first.env, "expert": first.expert})
    assert [e.env for e in ReturnVsKTable.model_validate(one.json()).entries] == [first.env]
    none = client.get("/api/analyses/return-vs-k", params={"env": "Nope-v0"}).json()
    assert none["entries"] == [] and none["winner"] == table.winner


def test_return_vs_k_is_404_without_a_table(
    client: TestClient, monkeypatch: pytest.MonkeyPatch
) -> None:
    import app.api.analyses as analyses

    monkeypatch.setattr(analyses, "load_return_vs_k", lambda: None)
    resp = client.get("/api/analyses/return-vs-k")
    assert resp.status_code == 404 and "no return-vs-k table" in resp.json()["detail"]


def test_analysis_schema_offers_the_criteria(client: TestClient) -> None:
    schema = client.get("/api/schema/analysis").json()
    assert schema["defaults"]["criterion"] == DEFAULT_CRITERION
    prop = schema["schema"]["properties"]["criterion"]
    assert prop["enum"] == list(CRITERIA) and "argmin" in prop["description"]


def test_the_job_summary_keeps_the_selection_headline() -> None:
    # The service keeps only the small fields of a result in the job's summary (the datasets
    # page and the alerts read summary.selection.chosen_k): the criteria must not crowd it out.
    import numpy as np

    from app.service import digest
    from ilpo.diagnostics.selection import AnalysisConfig, analyze_dataset
    from tests.test_kcriteria import simplex_blobs
    from tests.test_selection import make_dataset

    data = make_dataset(simplex_blobs(3, 40, seed=3), actions=np.repeat(np.arange(3), 40))
    result = analyze_dataset(data, AnalysisConfig(k_max=20))
    summary = digest(result)
    assert summary["selection"]["chosen_k"] == 3 and "runner_up" in summary["selection"]
    assert summary["evidence"]["k"] == 3 and "criteria" not in summary

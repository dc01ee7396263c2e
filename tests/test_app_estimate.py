"""``POST /api/estimate`` (issue 29): a run's or sweep's cost from the finished runs of this
server, the default calibration without them, and nothing created. In-process, with the
FakeExecutor: the finished runs report their summaries (with ``timings``) over ingest."""

from __future__ import annotations

from typing import Any

import pytest
from app_fixtures import *  # noqa: F403
from app_fixtures import FakeExecutor, ingest, started, wait_for
from fastapi.testclient import TestClient

from app.estimate import DEFAULT_RATES, CostEstimate, EstimateRequest

RUN: dict[str, Any] = {
    "env": "CartPole-v1",
    "method": "ilpo-mp",
    "dataset_size": 1000,
    "pretrain": {"epochs": 2},
    "latent": {"epochs": 4},
    "remap": {"steps": 200, "final_episodes": 2},
}
# 1,000 transitions recorded in 2 s, clustering 1.0 in 0.5 s, 64 pre-training steps in
# 0.64 s, 128 latent steps in 1.28 s, 200 remapping steps in 2 s, 2 episodes in 0.5 s and
# 3 s outside the phases
TIMINGS = {"dataset": 2.0, "clustering": 0.5, "pretrain": 0.64, "latent": 1.28, "remap": 2.0,
           "eval": 0.5}  # fmt: skip
TIMINGS["total"] = sum(TIMINGS.values()) + 3.0


def finish(
    client: TestClient,
    executor: FakeExecutor,
    job_id: int,
    summary: dict[str, Any],
    recorded: bool = True,
    token: str | None = None,
) -> None:
    """Reports a finished run as its worker would: the recording event, then the summary."""
    token = token or started(executor, job_id).token
    events = [{"kind": "info", "message": "recorded 1000 transitions to x.npz"}] if recorded else []
    assert ingest(client, job_id, token, {"seq": 0, "events": events}).status_code == 200
    body = {"seq": 1, "result": {"status": "succeeded", **summary}}
    assert ingest(client, job_id, token, body).status_code == 200


def post(client: TestClient, body: dict[str, Any]) -> CostEstimate:
    # the request is the model the route takes, the reply the model it returns
    resp = client.post("/api/estimate", json=EstimateRequest.model_validate(body).model_dump())
    assert resp.status_code == 200, resp.text
    return CostEstimate.model_validate(resp.json())


def test_estimate_rests_on_this_servers_finished_runs(
    client: TestClient, executor: FakeExecutor
) -> None:
    bigger = {**RUN, "dataset_size": 4000, "pretrain": {"epochs": 1}, "latent": {"epochs": 10},
              "remap": {"steps": 1000, "final_episodes": 10}}  # fmt: skip
    # an empty server: the default calibration, said so
    fresh = post(client, {"run": bigger})
    assert fresh.based_on == 0 and "latent" in fresh.default_phases
    latent = next(p for p in fresh.phases if p.phase == "latent")
    assert latent.basis == "default"
    assert latent.seconds == pytest.approx(1250 / DEFAULT_RATES["single"]["latent"])
    assert "default calibration" in fresh.summary
    # one finished run of CartPole ILPO-MP with measured phases
    run = client.post("/api/runs", json=RUN).json()
    finish(
        client, executor, run["id"], {"timings": TIMINGS, "dataset": {"path": "x", "size": 1000}}
    )
    executor.exit(run["id"])
    wait_for(lambda: client.get(f"/api/runs/{run['id']}").json()["status"] == "succeeded")
    out = post(client, {"run": bigger, "runs": 2})
    phases: dict[str, Any] = {p.phase: p for p in out.job_estimates[0].phases}
    # 4,000 at 500/s, 16 at 2/s, 125 at 100/s, 1,250 at 100/s, 1,000 at 100/s, 10 at 4/s, 3 s
    expected = {"dataset": 8.0, "clustering": 8.0, "pretrain": 1.25, "latent": 12.5,
                "remap": 10.0, "eval": 2.5, "overhead": 3.0}  # fmt: skip
    for phase, seconds in expected.items():
        assert phases[phase].seconds == pytest.approx(seconds, rel=1e-6), phase
        assert phases[phase].basis == "measured" and phases[phase].runs == 1
    # the second seed finds the recording cached; two workers run the two seeds at once
    second = {p.phase: p.seconds for p in out.job_estimates[1].phases}
    assert second["dataset"] == 0
    one, two = (sum(expected.values()), sum(expected.values()) - 8.0)
    assert out.worker_seconds == pytest.approx(one + two)
    assert out.wall_seconds == pytest.approx(one)
    assert out.based_on == 1 and out.default_phases == [] and out.members == 2
    assert out.workers == 2 and not out.confirm
    # nothing was created
    assert client.get("/api/runs").json()["total"] == 1


def test_a_sweeps_estimate_counts_its_group_once_and_asks_above_the_threshold(
    client: TestClient, executor: FakeExecutor
) -> None:
    sweep = {"env": "CartPole-v1", "methods": ["ilpo-mp"], "experts": ["deterministic"],
             "seeds": 2, "remaps": 1, "run": {k: v for k, v in RUN.items()
                                               if k not in ("env", "method")}}  # fmt: skip
    created = client.post("/api/sweeps", json=sweep).json()
    spec = started(executor, created["group_jobs"][0])
    # the group's members share its timings (batched: latent 2 x 128 steps in 1.28 s)
    timings = {**TIMINGS, "total": TIMINGS["total"]}
    for member in spec.config["members"]:
        summary = {"timings": timings, "ensemble_size": 2, "dataset": {"path": "x", "size": 1000}}
        finish(client, executor, member["job_id"], summary, token=spec.token)
    assert ingest(client, spec.job_id, spec.token, {"result": {"status": "succeeded"}}).is_success
    executor.exit(spec.job_id)
    wait_for(lambda: client.get(f"/api/sweeps/{created['id']}").json()["status"] == "succeeded")
    out = post(client, {"sweep": {**sweep, "seeds": 4}})
    assert out.kind == "sweep" and out.jobs == 1 and out.members == 4
    latent = next(p for p in out.phases if p.phase == "latent")
    # one measurement of two runs: 256 member-steps in 1.28 s = 200/s; 4 x 128 steps: 2.56 s
    assert latent.basis == "measured" and latent.runs == 2 and out.based_on == 2
    assert latent.seconds == pytest.approx(4 * 128 / 200)
    # the dataset is cached? not here (no file was written): recorded at 1,000 / 2 s
    assert next(p for p in out.phases if p.phase == "dataset").seconds == pytest.approx(2.0)
    # 13 members is above the confirmation threshold; 12 is not
    assert post(client, {"sweep": {**sweep, "seeds": 13}}).confirm
    assert not post(client, {"sweep": {**sweep, "seeds": 12}}).confirm
    assert client.get("/api/sweeps").json()["total"] == 1  # nothing created


BAD: list[tuple[dict[str, Any], list[str]]] = [
    ({}, ["body"]),
    ({"run": RUN, "sweep": {"env": "CartPole-v1"}}, ["body"]),
    ({"run": {**RUN, "latent": {"epochs": 0}}}, ["body", "run", "latent", "epochs"]),
    ({"sweep": {"seeds": 0}}, ["body", "sweep", "seeds"]),
    ({"run": RUN, "runs": 0}, ["body", "runs"]),
]


def test_a_bad_estimate_request_is_422_at_its_field(client: TestClient) -> None:
    for body, loc in BAD:
        resp = client.post("/api/estimate", json=body)
        assert resp.status_code == 422, resp.text
        locs = [[str(p) for p in e["loc"]] for e in resp.json()["detail"]]
        assert any(found[: len(loc)] == loc for found in locs), (body, locs)

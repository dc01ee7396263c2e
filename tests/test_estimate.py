"""``app.estimate``: worker time per phase from a constructed history, exactly (issue 29)."""

from __future__ import annotations

import math
from typing import Any

import pytest

from app.estimate import (
    CONFIRM_MEMBERS,
    DEFAULT_RATES,
    Budget,
    Measured,
    estimate,
    plan_run,
    plan_sweep,
    rate_for,
    schedule,
)
from ilpo.config import RunConfig
from ilpo.sweeps.config import SweepConfig

SMALL = {"dataset_size": 1000, "pretrain": {"epochs": 2}, "latent": {"epochs": 4}}
SMALL_REMAP = {"steps": 200, "final_episodes": 2}


def measured(
    method: str = "ilpo-mp",
    engine: str = "single",
    members: int = 1,
    recorded: bool = True,
    env: str = "CartPole-v1",
    ids: tuple[int, ...] = (1,),
    **seconds: float,
) -> Measured:
    config = {"method": method, **SMALL, "remap": SMALL_REMAP}
    return Measured(
        env=env,
        method=method,
        engine=engine,  # type: ignore[arg-type]
        members=members,
        budget=Budget.of(config),
        recorded=recorded,
        seconds=seconds,
        run_ids=ids,
    )


# A single ILPO-MP run of 1,000 transitions (32 batches an epoch): 1,000 recorded in 2 s,
# clustering (1.0)^2 in 0.5 s, 2 x 32 pre-training steps in 0.64 s, 4 x 32 latent steps in
# 1.28 s, 200 remapping steps in 2 s, 2 episodes in 0.5 s, 3 s outside the phases.
FIRST: dict[str, Any] = dict(
    dataset=2.0, clustering=0.5, pretrain=0.64, latent=1.28, remap=2.0, eval=0.5, overhead=3.0
)


def test_budget_work_per_phase() -> None:
    budget = Budget.of(RunConfig(method="ilpo-mp", **SMALL, remap=SMALL_REMAP))  # type: ignore[arg-type]
    assert budget.work(1, recorded=True) == {
        "dataset": 1000.0,
        "clustering": 1.0,
        "pretrain": 64.0,
        "latent": 128.0,
        "remap": 200.0,
        "eval": 2.0,
        "overhead": 1.0,
    }
    # three seeds batched: the per-member phases x 3, the data once; ILPO has no pre-training
    ilpo = Budget.of({"method": "ilpo", **SMALL, "remap": SMALL_REMAP})
    work = ilpo.work(3, recorded=False)
    assert (work["dataset"], work["clustering"], work["pretrain"]) == (0.0, 0.0, 0.0)
    assert (work["latent"], work["remap"], work["eval"]) == (384.0, 600.0, 6.0)
    # |Z| = auto clusters even for ILPO
    assert (
        Budget.of({"method": "ilpo", "latents": "auto", **SMALL}).work(1, False)["clustering"]
        == 1.0
    )


def test_exact_estimate_of_a_run_from_a_constructed_history() -> None:
    # a second run of the same env and method, its dataset read from the cache
    second = measured(recorded=False, ids=(2,), latent=0.72, remap=2.0, eval=0.5, overhead=1.0)
    history = [measured(**FIRST), second]
    assert rate_for(history, "CartPole-v1", "ilpo-mp", "single", "latent").value == pytest.approx(
        (128 + 128) / (1.28 + 0.72)  # pooled: sum of work over sum of seconds
    )
    config = RunConfig(
        method="ilpo-mp",
        dataset_size=4000,
        pretrain={"epochs": 1},  # type: ignore[arg-type]
        latent={"epochs": 10},  # type: ignore[arg-type]
        remap={"steps": 1000, "final_episodes": 10},  # type: ignore[arg-type]
    )
    out = estimate("run", plan_run(config, 1), history, workers=2)
    phases: dict[str, Any] = {p.phase: p for p in out.phases}
    # 4,000 transitions at 500/s; (4.0)^2 at 2/s; 125 steps at 100/s; 1,250 at 128/s;
    # 1,000 env steps at 100/s; 10 episodes at 4/s; 1 job at 1 / 2 s (3 s and 1 s pooled)
    expected = {
        "dataset": 8.0,
        "clustering": 8.0,
        "pretrain": 1.25,
        "latent": 1250 / 128,
        "remap": 10.0,
        "eval": 2.5,
        "overhead": 2.0,
    }
    for phase, seconds in expected.items():
        assert phases[phase].seconds == pytest.approx(seconds), phase
        assert phases[phase].basis == "measured"
    assert phases["latent"].runs == 2 and phases["dataset"].runs == 1
    total = sum(expected.values())
    assert out.worker_seconds == pytest.approx(total)
    assert out.wall_seconds == pytest.approx(total)
    assert out.based_on == 2 and out.default_phases == [] and out.members == 1
    assert not out.confirm
    assert out.summary.startswith("1 run: about 42 s of worker time, from 2 finished runs")
    assert "from 2 finished runs of CartPole-v1 on this server" in out.summary


def test_a_sweep_from_single_runs_and_the_default() -> None:
    # only a single ILPO-MP run is known: the sweep's batched groups take its rates as
    # "other-engine" (ILPO's latent phase: "other-engine" too, any method of the env)
    history = [measured(**FIRST)]
    sweep = SweepConfig(
        env="CartPole-v1",
        methods=["ilpo", "ilpo-mp"],
        seeds=3,
        remaps=1,
        run={**SMALL, "remap": SMALL_REMAP},
    )
    jobs = plan_sweep(sweep)
    # ilpo x (deterministic, noisy), then ilpo-mp: each recording is made by its first group
    assert [(j.label, j.members, j.engine, j.recorded) for j in jobs] == [
        ("ilpo-deterministic", 3, "batched", True),
        ("ilpo-noisy", 3, "batched", True),
        ("ilpo-mp-deterministic", 3, "batched", False),
        ("ilpo-mp-noisy", 3, "batched", False),
    ]
    out = estimate("sweep", jobs, history, workers=2, ahead=5)
    first = out.job_estimates[0]
    by_phase = {p.phase: p for p in first.phases}
    assert by_phase["latent"].basis == "other-engine"
    # single runs' 100 steps/s, times the calibration's batched speed-up
    speedup = DEFAULT_RATES["batched"]["latent"] / DEFAULT_RATES["single"]["latent"]
    assert by_phase["latent"].seconds == pytest.approx(3 * 128 / (100 * speedup))
    assert by_phase["dataset"].basis == "other-methods"  # the recording: any engine
    assert by_phase["pretrain"].basis == "none" and by_phase["pretrain"].seconds == 0
    mp = {p.phase: p for p in out.job_estimates[2].phases}
    assert mp["latent"].basis == "other-engine" and mp["dataset"].basis == "none"
    assert out.members == 12 and out.jobs == 4 and not out.confirm  # 12 is not above 12
    assert out.wall_seconds == pytest.approx(schedule([j.seconds for j in out.job_estimates], 2))
    assert "after the 5 jobs ahead" in out.summary
    # nothing of the environment: the default calibration, said so
    fresh = estimate("sweep", jobs, [measured(env="Acrobot-v1", **FIRST)], workers=2)
    latent = {p.phase: p for p in fresh.job_estimates[0].phases}["latent"]
    assert latent.basis == "default" and latent.runs == 0
    assert latent.seconds == pytest.approx(3 * 128 / DEFAULT_RATES["batched"]["latent"])
    assert fresh.based_on == 0 and "latent" in fresh.default_phases
    assert "from the default calibration (no finished run of CartPole-v1" in fresh.summary


def test_batched_history_is_preferred_for_a_batched_group() -> None:
    single = measured(**FIRST)
    group = measured(engine="batched", members=4, recorded=False, ids=(5, 6, 7, 8), latent=2.56)
    rate = rate_for([single, group], "CartPole-v1", "ilpo-mp", "batched", "latent")
    assert rate.basis == "measured" and rate.runs == 4
    assert rate.value == pytest.approx(4 * 128 / 2.56)
    # a single run still reads the single run's rate
    assert rate_for([single, group], "CartPole-v1", "ilpo-mp", "single", "latent").value == 100


def test_confirmation_thresholds_and_schedule() -> None:
    assert schedule([3, 2, 2, 1], 2) == 4
    assert schedule([], 2) == 0
    many = estimate("run", plan_run(RunConfig(), CONFIRM_MEMBERS + 1), [], workers=2)
    assert many.confirm and many.members == CONFIRM_MEMBERS + 1
    # only the first of the seeds records the dataset
    assert [j.recorded for j in plan_run(RunConfig(), 3)] == [True, False, False]
    assert not any(j.recorded for j in plan_run(RunConfig(), 2, cached=True))
    # a paper-budget run from the default calibration costs well under an hour, and
    # 50,000 transitions' clustering (2,500 (k transitions)^2) is most of an ILPO-MP run
    paper = estimate("run", plan_run(RunConfig(method="ilpo-mp"), 1), [], workers=2)
    assert paper.worker_hours < 1 and not paper.confirm
    assert math.isfinite(paper.wall_seconds)


def test_a_pixel_environment_from_the_default_says_it_is_a_lower_bound() -> None:
    jobs = plan_run(RunConfig(env="ilpo/PongPixels-v0"), 1)
    out = estimate("run", jobs, [], workers=1, pixels=True)
    assert out.notes and "lower bound" in out.summary
    measured_env = [measured(env="ilpo/PongPixels-v0", method="ilpo", **FIRST)]
    no_default = estimate(
        "run",
        plan_run(RunConfig(env="ilpo/PongPixels-v0"), 1),
        measured_env,
        workers=1,
        pixels=True,
    )
    assert no_default.default_phases == [] and no_default.notes == []

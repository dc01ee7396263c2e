"""The sweep (ilpo.sweeps.runner, ``ilpo sweep``): config, groups, aggregates, resume, CLI
errors."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from pydantic import ValidationError

from ilpo.cli import EXIT_USAGE, main
from ilpo.summary import CollapseVerdict, CurvePoint, RemapRun, RunSummary
from ilpo.sweeps.runner import (
    LOCK_FILE,
    SweepConfig,
    SweepError,
    aggregate,
    member_record,
    read_sweep,
    run_sweep,
    sweep_lock,
    sweep_status,
)
from ilpo.testing import TINY_BUDGETS

TINY = {k: v for k, v in TINY_BUDGETS.items()}


# ----------------------------------------------------------------------------- config


@pytest.mark.parametrize(
    ("values", "where"),
    [
        ({"methods": []}, "methods"),
        ({"experts": []}, "experts"),
        ({"seeds": 0}, "seeds"),
        ({"seeds": []}, "seeds"),
        ({"seeds": [1, 1]}, "seeds"),
        ({"remaps": 0}, "remaps"),
        ({"methods": ["ilpo", "ilpo"]}, "methods"),
        ({"run": {"seed": 3}}, "set by the sweep"),
        ({"run": {"remap": {"repeats": 3}}}, "remaps"),
        ({"run": {"latent": {"epochs": -1}}}, "run.latent.epochs"),
        ({"latents": {"guided": 4}}, "not one of the sweep's methods"),
        ({"env": "CartPole-v0", "methods": ["ilpo-mp"]}, "mode prior"),
    ],
)
def test_bad_sweeps_are_refused_with_the_field_named(values: dict, where: str) -> None:
    with pytest.raises(ValidationError) as info:
        SweepConfig.model_validate(values)
    assert where in str(info.value)


def test_groups_one_per_method_expert_and_latents_with_the_papers_defaults() -> None:
    config = SweepConfig(
        env="MountainCar-v0",
        methods=["ilpo", "ilpo-mp", "guided"],
        experts=["deterministic", "noisy:0.3"],
        seeds=12,
        remaps=25,
        latents={"guided": [3, 5]},
        run={"latent": {"epochs": 7}, "dataset_size": 500},
    )
    groups = config.groups()
    assert [g.key for g in groups] == [
        "ilpo-deterministic",
        "ilpo-noisy0.3",
        "ilpo-mp-deterministic",
        "ilpo-mp-noisy0.3",
        "guided-deterministic-z3",
        "guided-deterministic-z5",
        "guided-noisy0.3-z3",
        "guided-noisy0.3-z5",
    ]
    assert config.n_members == 8 * 12
    by_key = {g.key: g for g in groups}
    # |Z|: the number of actions for ILPO, the selected k for ILPO-MP, the given k for guided
    assert by_key["ilpo-deterministic"].config.latents is None
    assert by_key["ilpo-mp-noisy0.3"].config.latents == "auto"
    assert by_key["guided-noisy0.3-z5"].config.latents == 5
    noisy = by_key["ilpo-noisy0.3"].config
    assert (noisy.expert, noisy.noise, noisy.env) == ("noisy", 0.3, "MountainCar-v0")
    for g in groups:
        assert g.seeds == list(range(12))
        assert g.config.remap.repeats == 25
        assert g.config.latent.epochs == 7 and g.config.dataset_size == 500
    assert by_key["ilpo-deterministic"].member_config(4).seed == 4
    assert SweepConfig(seeds="3,5").seed_list == [3, 5]


# ----------------------------------------------------------------------------- aggregates


def _summary(
    final: float, per_remap: list[float], collapsed: bool, curve: list[float]
) -> RunSummary:
    verdict = CollapseVerdict(
        state="collapsed" if collapsed else "healthy", collapsed=collapsed,
        ever_collapsed=collapsed, collapsed_fraction=0.0, flagged_fraction=0.0,
        longest_streak=0, final_unique_latents=1 if collapsed else 3,
        mean_unique_latents_end=1.0, steps=10, threshold=1, window=5, verdict="-",
    )  # fmt: skip
    return RunSummary(
        status="succeeded",
        final_return=final,
        remap_runs=[
            RemapRun(seed=i, final_return=r, return_curve=[]) for i, r in enumerate(per_remap)
        ],
        return_curve=[CurvePoint(step=s, value=v) for s, v in zip((0, 50), curve, strict=True)],
        collapse=verdict,
        latents=3,
        expert_return=110.0,
        random_return=10.0,
    )


def test_aggregates_match_hand_computed_statistics() -> None:
    config = SweepConfig(methods=["ilpo"], experts=["deterministic"], seeds=4, remaps=2)
    group = config.groups()[0]
    members = [
        member_record(group, 0, "succeeded", _summary(10.0, [5.0, 15.0], False, [0.0, 10.0]),
                      [(10, 3.0), (20, 2.0)]),
        member_record(group, 1, "succeeded", _summary(20.0, [20.0, 20.0], True, [2.0, 20.0]),
                      [(10, 1.0), (20, 1.0)]),
        member_record(group, 2, "succeeded", _summary(30.0, [25.0, 35.0], False, [4.0, 30.0]),
                      [(10, 2.0), (20, 3.0)]),
        member_record(group, 3, "failed", None, error="boom"),
    ]  # fmt: skip
    summary = aggregate(config, list(reversed(members)))
    assert [m.seed for m in summary.members] == [0, 1, 2, 3]
    assert summary.status == "failed"
    assert summary.members[0].final_returns == [5.0, 15.0]  # one per remap
    g = summary.groups[0]
    assert (g.seeds, g.finished, g.seeds_collapsed, g.latents) == (4, 3, 1, [3])
    f = g.final_return
    assert f is not None and f.n == 3 and f.mean == pytest.approx(20.0)
    assert f.std == pytest.approx(10.0)  # sample std of 10, 20, 30
    half = 4.302652729911275 * 10.0 / math.sqrt(3)  # t(0.975, 2) * s / sqrt(n)
    assert f.ci95 == pytest.approx((20.0 - half, 20.0 + half))
    assert g.normalized_score == pytest.approx((20.0 - 10.0) / (110.0 - 10.0))
    assert (g.expert_return, g.random_return) == (110.0, 10.0)
    assert g.return_curve.steps == [0, 50]
    assert g.return_curve.mean == pytest.approx([2.0, 20.0])
    assert g.return_curve.std == pytest.approx([2.0, 10.0])
    assert g.unique_latents.mean == pytest.approx([2.0, 2.0])
    assert g.unique_latents.std == pytest.approx([1.0, 1.0])
    assert g.unique_latents.n == [3, 3]


def test_sweep_status_from_member_statuses() -> None:
    assert sweep_status(["queued", "queued"]) == "queued"
    assert sweep_status(["succeeded", "queued"]) == "running"
    assert sweep_status(["running", "failed"]) == "running"
    assert sweep_status(["succeeded", "succeeded"]) == "succeeded"
    assert sweep_status(["succeeded", "cancelled", "failed"]) == "cancelled"
    assert sweep_status(["succeeded", "pending"]) == "cancelled"
    assert sweep_status(["succeeded", "crashed"]) == "crashed"


# ----------------------------------------------------------------------------- run / resume


def tiny_sweep(**overrides: object) -> SweepConfig:
    values = {"methods": ["ilpo"], "experts": ["deterministic"], "seeds": 2, "remaps": 2,
              "run": TINY, **overrides}  # fmt: skip
    return SweepConfig.model_validate(values)


def test_run_sweep_writes_sweep_json_and_resume_runs_only_unfinished(tmp_path: Path) -> None:
    config = tiny_sweep()
    out = tmp_path / "sweep"
    first = run_sweep(config, out, workers=1)
    assert first.status == "succeeded"
    on_disk = read_sweep(out)
    assert on_disk is not None and on_disk.status == "succeeded"
    assert [len(m.final_returns) for m in on_disk.members] == [2, 2]  # one per remap
    assert on_disk.groups[0].final_return is not None and on_disk.groups[0].final_return.n == 2
    assert on_disk.members[0].unique_latents is not None
    assert on_disk.members[0].unique_latents.points > 0
    kept = out / "ilpo-deterministic" / "seed-0" / "summary.json"
    redo = out / "ilpo-deterministic" / "seed-1"
    kept_text, kept_mtime = kept.read_text(), kept.stat().st_mtime_ns
    # seed 1 "crashed" half-way: its summary says it was stopped, its metrics are partial
    (redo / "summary.json").write_text(json.dumps({"status": "stopped"}))
    (redo / "marker").write_text("stale output of the unfinished run")
    resumed = run_sweep(config, out, workers=1)
    assert resumed.status == "succeeded"
    assert kept.read_text() == kept_text and kept.stat().st_mtime_ns == kept_mtime
    assert not (redo / "marker").exists()  # the unfinished member ran again from scratch
    assert json.loads((redo / "summary.json").read_text())["status"] == "succeeded"


def test_a_sweep_resumes_from_summaries_and_unique_latents_alone(tmp_path: Path) -> None:
    # Given a finished sweep whose members kept only what experiments/ commits
    from ilpo.sweeps.runner import UNIQUE_FILE, write_unique_file

    config = tiny_sweep()
    out = tmp_path / "sweep"
    first = run_sweep(config, out, workers=1)
    for member in sorted(out.glob("*/seed-*")):
        assert write_unique_file(member) > 0
        for path in member.iterdir():
            if path.name not in ("summary.json", UNIQUE_FILE):
                path.unlink()
    mtimes = {p: p.stat().st_mtime_ns for p in out.glob("*/seed-*/summary.json")}
    # When it is resumed (on another machine, say)
    again = run_sweep(config, out, workers=1)
    # Then nothing runs again and the records are the same
    assert {p: p.stat().st_mtime_ns for p in out.glob("*/seed-*/summary.json")} == mtimes
    assert [m.final_returns for m in again.members] == [m.final_returns for m in first.members]
    assert [m.unique_latents for m in again.members] == [m.unique_latents for m in first.members]


def test_a_directory_of_another_sweep_is_refused(tmp_path: Path) -> None:
    out = tmp_path / "s"
    out.mkdir()
    summary = aggregate(tiny_sweep(), [])
    (out / "sweep.json").write_text(summary.model_dump_json())
    with pytest.raises(SweepError, match="different sweep"):
        run_sweep(tiny_sweep(seeds=3), out, workers=1)


def test_a_directory_another_sweep_process_runs_is_refused_untouched(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # Given a sweep directory whose lock another process holds, mid-way through a member
    out = tmp_path / "busy"
    training = out / "ilpo-deterministic" / "seed-0"
    training.mkdir(parents=True)
    (training / "metrics.jsonl").write_text("{}\n")
    with sweep_lock(out):
        # When a second sweep (library or CLI) is started on it
        with pytest.raises(SweepError, match="another sweep process"):
            run_sweep(tiny_sweep(), out, workers=1)
        code = main(["sweep", "--out", str(out), "--methods", "ilpo", "--quiet"])
        err = capsys.readouterr().err
        # Then it is refused in one line and the running member's files are left alone
        assert code == EXIT_USAGE and len(err.strip().splitlines()) == 1
        assert "another sweep process" in err
        assert (training / "metrics.jsonl").is_file()
        assert (out / LOCK_FILE).read_text().strip().isdigit()  # the holder's pid
    # Once the holder is done, the directory is free again
    assert run_sweep(tiny_sweep(), out, workers=1).status == "succeeded"


# ----------------------------------------------------------------------------- CLI


@pytest.mark.parametrize(
    ("args", "text"),
    [
        (["--methods"], "--methods"),
        (["--experts"], "--experts"),
        (["--seeds", "0"], "--seeds"),
        (["--remaps", "0"], "--remaps"),
        (["--env", "CartPole-v0", "--methods", "ilpo-mp"], "mode prior"),
        (["--latents", "ilpo"], "METHOD=K"),
        (["--remap.repeats", "4"], "remaps"),
    ],
)
def test_cli_bad_input_exits_2_with_one_line(
    args: list[str], text: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code = main(["sweep", "--out", str(tmp_path / "o"), *args])
    err = capsys.readouterr().err
    assert code == EXIT_USAGE
    assert len(err.strip().splitlines()) == 1 and text in err
    assert not (tmp_path / "o").exists()


def test_cli_sweep_two_workers_succeeds(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "cli"
    code = main([
        "sweep", "--out", str(out), "--methods", "ilpo", "ilpo-mp", "--experts", "deterministic",
        "--seeds", "1", "--remaps", "1", "--workers", "2", "--quiet",
        "--dataset-size", "400", "--pretrain.epochs", "1", "--latent.epochs", "1",
        "--remap.steps", "60", "--remap.eval-every", "30", "--remap.final-episodes", "1",
    ])  # fmt: skip
    assert code == 0, capsys.readouterr().err
    summary = read_sweep(out)
    assert summary is not None and summary.status == "succeeded"
    assert [g.group for g in summary.groups] == ["ilpo-deterministic", "ilpo-mp-deterministic"]
    assert all(g.finished == 1 for g in summary.groups)
    assert "ilpo-mp-deterministic" in capsys.readouterr().out

"""The fidelity settings' bad input (CLI exit 2, REST 422), calibrated noise and references."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from app_fixtures import *  # noqa: F403
from app_fixtures import MINIMAL_RUN, FakeExecutor, make_settings
from fastapi.testclient import TestClient
from pydantic import ValidationError

import ilpo.experts.references as references
from app.main import create_app
from ilpo.cli import main
from ilpo.config import RunConfig
from ilpo.priors import binary_dimensions, prior_features

CHOICES = [
    (["--observation", "whitened"], "invalid choice: 'whitened'"),
    (["--prior-features", "pca"], "invalid choice: 'pca'"),
    (["--remap.protocol", "ilpo"], "invalid choice: 'ilpo'"),
]
CHECKED = [
    (["--env", "CartPole-v1", "--observation", "expert"], "has no observation statistics"),
    (["--env", "CartPole-v1", "--noise", "paper"], "reports no noisy expert return"),
]


@pytest.mark.parametrize(("args", "message"), CHOICES)
def test_unknown_setting_names_exit_2_with_one_error_line(
    tmp_path: Path, capsys, args, message
) -> None:
    # Names outside a Literal are argparse's choices (its usage, then one error line).
    with pytest.raises(SystemExit) as exit_info:
        main(["run", "--quiet", "--out", str(tmp_path), *args])
    err = capsys.readouterr().err
    assert exit_info.value.code == 2
    errors = [line for line in err.splitlines() if "error:" in line]
    assert len(errors) == 1 and message in errors[0]


@pytest.mark.parametrize(("args", "message"), CHECKED)
def test_settings_an_env_cannot_take_exit_2_with_one_line(
    tmp_path: Path, capsys, args, message
) -> None:
    code = main(["run", "--quiet", "--out", str(tmp_path), *args])
    err = capsys.readouterr().err
    assert code == 2
    assert message in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1


@pytest.fixture(scope="module")
def refusing_client(tmp_path_factory: pytest.TempPathFactory) -> Iterator[TestClient]:
    """One service for the refused submissions below (a 422 stores nothing): starting an app
    per case cost most of each case."""
    settings = make_settings(tmp_path_factory.mktemp("refusing"))
    with TestClient(create_app(settings, FakeExecutor())) as c:
        yield c


@pytest.mark.parametrize(
    ("changes", "field", "reason"),
    [
        ({"observation": "whitened"}, "observation", "Input should be"),
        ({"prior_features": "pca"}, "prior_features", "Input should be"),
        ({"remap": {"protocol": "ilpo"}}, "protocol", "Input should be"),
        ({"observation": "expert"}, "", "has no observation statistics"),
        ({"noise": "paper"}, "", "reports no noisy expert return"),
    ],
)
def test_bad_fidelity_settings_get_422(refusing_client: TestClient, changes, field, reason) -> None:
    resp = refusing_client.post("/api/runs", json={**MINIMAL_RUN, **changes})  # CartPole
    assert resp.status_code == 422, resp.text
    errors = resp.json()["detail"]
    # (a setting checked against the environment is the whole config's error: no field)
    assert any((not field or field in map(str, e["loc"])) and reason in e["msg"] for e in errors), (
        errors
    )


def test_noise_paper_is_accepted_where_the_paper_gives_a_noisy_return() -> None:
    config = RunConfig(env="MountainCar-v0", expert="noisy", noise="paper")
    assert config.noise == "paper"
    assert RunConfig(env="MountainCar-v0", noise="0.35").noise == 0.35  # CLI strings still parse
    with pytest.raises(ValidationError, match="it does for MountainCar-v0"):
        RunConfig(env="Acrobot-v1", noise="paper")


def test_calibrated_noise_is_reproducible_from_its_seed_and_cached(
    tmp_path: Path, monkeypatch
) -> None:
    first = references.calibrated_noise(
        "MountainCar-v0", episodes=4, iterations=3, root=tmp_path / "a"
    )
    again = references.calibrated_noise(
        "MountainCar-v0", episodes=4, iterations=3, root=tmp_path / "b"
    )
    assert first == again
    assert first.steps[0][0] == 0.5 and first.steps[1][0] in (0.25, 0.75)
    assert first.noise in [n for n, _ in first.steps] and first.target == -186.0

    def no_replay(*args, **kwargs):
        raise AssertionError("a cached calibration is not replayed")

    monkeypatch.setattr(references, "_play", no_replay)
    assert (
        references.calibrated_noise("MountainCar-v0", episodes=4, iterations=3, root=tmp_path / "a")
        == first
    )
    with pytest.raises(ValueError, match="reports no noisy expert return"):
        references.calibrated_noise("CartPole-v1", root=tmp_path)


def test_bisection_moves_towards_the_target(tmp_path: Path, monkeypatch) -> None:
    # A stand-in return that falls linearly with the noise: -105 at 0, -205 at 1.
    monkeypatch.setattr(
        references, "_play", lambda env, policy, noise, n, seed: [-105.0 - 100.0 * noise] * n
    )
    cal = references.calibrated_noise("MountainCar-v0", episodes=3, iterations=12, root=tmp_path)
    assert cal.noise == pytest.approx(0.81, abs=1e-3) and cal.mean == pytest.approx(-186.0, abs=0.1)


def test_references_are_cached_with_their_interval(tmp_path: Path, monkeypatch) -> None:
    ref = references.reference("CartPole-v1", "random", episodes=12, root=tmp_path)
    assert len(ref.returns) == 12 and ref.expert == "none" and ref.ci95 > 0
    x = np.asarray(ref.returns)
    from scipy.stats import t

    assert ref.ci95 == pytest.approx(t.ppf(0.975, 11) * x.std(ddof=1) / np.sqrt(12))
    monkeypatch.setattr(references, "_play", lambda *a: (_ for _ in ()).throw(AssertionError))
    assert references.reference("CartPole-v1", "random", episodes=12, root=tmp_path) == ref


def test_prior_features_standardise_and_drop_binary_dimensions() -> None:
    rng = np.random.default_rng(0)
    states = np.c_[rng.normal(size=(50, 2)) * [1.0, 100.0], rng.integers(0, 2, (50, 1))]
    deltas = rng.normal(size=(50, 3)) * [0.001, 10.0, 1.0]
    assert prior_features(deltas, "raw") is deltas
    std = prior_features(deltas, "standardized")
    assert np.allclose(std.std(axis=0), 1) and np.allclose(std.mean(axis=0), 0)
    assert binary_dimensions(states).tolist() == [2]
    dropped = prior_features(deltas, "no-binary", states)
    assert dropped.shape == (50, 2) and np.allclose(dropped, std[:, :2])
    with pytest.raises(ValueError, match="unknown prior features"):
        prior_features(deltas, "pca")


def test_runs_reuse_the_cached_references(tmp_path: Path, monkeypatch) -> None:
    from ilpo.running.pipeline import run_pipeline
    from ilpo.testing import tiny_run_config

    config = tiny_run_config(reference_episodes=3)
    first = run_pipeline(config, tmp_path / "a", data_root=tmp_path / "data")
    expert = references.reference("CartPole-v1", "deterministic", 0.0, 3, root=tmp_path / "data")
    rand = references.reference("CartPole-v1", "random", episodes=3, root=tmp_path / "data")
    assert (first.expert_return, first.random_return) == (expert.mean, rand.mean)
    monkeypatch.setattr(references, "_play", lambda *a: (_ for _ in ()).throw(AssertionError))
    second = run_pipeline(
        config.model_copy(update={"seed": 1}), tmp_path / "b", data_root=tmp_path / "data"
    )
    assert (second.expert_return, second.random_return) == (expert.mean, rand.mean)
    from ilpo.running.group import run_group

    group = run_group(
        config, [2, 3], [tmp_path / "g2", tmp_path / "g3"], data_root=tmp_path / "data"
    )
    assert [(s.expert_return, s.random_return) for s in group] == [(expert.mean, rand.mean)] * 2


def test_analyze_under_each_setting_equals_analysing_mapped_data(tmp_path: Path) -> None:
    from dataclasses import replace

    from ilpo.config import DatasetConfig
    from ilpo.data.datasets import observe_transitions, record_dataset
    from ilpo.diagnostics.selection import (
        AnalysisConfig,
        analyze_dataset,
        format_settings_table,
        settings_table,
    )
    from ilpo.experts.normalization import observation_map

    ds = record_dataset(DatasetConfig(env="MountainCar-v0", size=300, seed=1))
    base = AnalysisConfig(k_max=4, heatmap_samples=0, pca_samples=0)
    m = observation_map("expert", "MountainCar-v0")
    mapped = replace(ds, transitions=observe_transitions(ds.transitions, m))
    ours = analyze_dataset(ds, base.model_copy(update={"observation": "expert"}))
    theirs = analyze_dataset(mapped, base)
    assert ours["table1"]["state_action"] == pytest.approx(theirs["table1"]["state_action"])
    assert ours["table1"]["transition_action"] == pytest.approx(
        theirs["table1"]["transition_action"], abs=1e-6
    )
    assert ours["selection"]["chosen_k"] == theirs["selection"]["chosen_k"]
    rows = settings_table(ds, base)
    assert [(r["observation"], r["prior_features"]) for r in rows] == [
        (o, f)
        for o in ("raw", "expert", "standardized")
        for f in ("raw", "standardized", "no-binary")
    ]
    raw = analyze_dataset(ds, base)["table1"]
    assert rows[0]["transition_action"] == pytest.approx(raw["transition_action"])
    assert rows[1]["transition_action"] != pytest.approx(raw["transition_action"])
    assert "expert" in format_settings_table(rows)
    cartpole = record_dataset(DatasetConfig(env="CartPole-v1", size=200, seed=1))
    skipped = [r for r in settings_table(cartpole, base) if "skipped" in r]
    assert len(skipped) == 1 and "no observation statistics" in skipped[0]["skipped"]

"""A network of another shape, built through the config: the ensemble and batched remapping
derive their stacked forms from the modules, so they still equal the single runs (in torch:
the compiled loops of ilpo.native know the paper's shape only)."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest
import torch
from app_fixtures import missing_service
from pydantic import ValidationError
from test_ensemble import assert_same_points, assert_same_weights
from test_remap_batched import _one_thread, assert_same_run  # noqa: F401 (autouse)

from ilpo import native
from ilpo.cli import build_parser, config_from_args
from ilpo.config import CollapseConfig, LatentConfig, NetworkConfig, RemapConfig, RunConfig
from ilpo.networks import vector
from ilpo.networks.vector import ActionRemapper, LatentModel, seeded_latent_model
from ilpo.remapping.batched import ArnStack, LatentStack, final_evaluation_batched, remap_batched
from ilpo.remapping.single import final_evaluation, remap_actions, vector_arn
from ilpo.testing import synthetic_dataset
from ilpo.training.callbacks import Callback
from ilpo.training.ensemble import LatentEnsemble, learn_latent_policy_ensemble
from ilpo.training.single import learn_latent_policy
from ilpo.training.sinks import MemorySink

# other widths and an extra hidden layer in every part of both networks
VARIANT = RunConfig.model_validate(
    {
        "env": "CartPole-v1",
        "network": {"width": 12, "encoder_layers": 2, "generator_layers": 2},
        "remap": {
            "steps": 60, "eval_every": 30, "batch_size": 8, "final_episodes": 1,
            "arn_width": 10, "arn_encoder_layers": 2, "arn_hidden": "12,8,6",
        },
    }
)  # fmt: skip
OBS, Z, SEEDS = 4, 3, [3, 0]


def variant_model(seed: int) -> LatentModel:
    return seeded_latent_model(seed, OBS, Z, **VARIANT.network.model_dump())


def test_the_shape_fields_are_validated_and_build_the_variant() -> None:
    assert VARIANT.remap.arn_hidden == (12, 8, 6)
    model = variant_model(0)
    assert model.encoder.layers == ("fc1", "fc2", "fc3") and model.encoder.out_dim == 24
    assert model.generator == ("gen_fc2", "gen_fc3", "gen_out")
    arn = vector_arn(OBS, Z, 2, VARIANT.remap)
    assert arn.head == ("fc1", "fc2", "fc3", "out") and arn.fc3.out_features == 6
    # the compiled loops know the paper's shape only, of any width
    assert not native.knows_latent_model(model) and not native.knows_arn(arn)
    assert native.knows_latent_model(LatentModel(OBS, Z, 16))
    assert native.knows_arn(vector_arn(OBS, Z, 2, RemapConfig(arn_width=16, arn_hidden=(9, 5))))
    assert not LatentEnsemble([model]).native and not ArnStack([arn]).native
    for bad in ({"width": 4}, {"encoder_layers": 0}, {"generator_layers": 9}):
        with pytest.raises(ValidationError):
            NetworkConfig.model_validate(bad)
    for hidden in ((), (8, 0), (1, 2, 3, 4, 5), "a,b"):
        with pytest.raises(ValidationError):
            RemapConfig(arn_hidden=hidden)  # type: ignore[arg-type]


def test_the_cli_takes_the_shape_flags() -> None:
    flags = ["--network.width", "12", "--network.generator-layers", "2"]
    args = build_parser().parse_args(["run", "--out", "x", *flags, "--remap.arn-hidden", "12,8,6"])
    config = config_from_args(RunConfig, args)
    assert config.network == NetworkConfig(width=12, generator_layers=2)
    assert config.remap.arn_hidden == (12, 8, 6)


def test_a_variant_ensemble_trains_as_its_single_runs() -> None:
    dataset, labels = synthetic_dataset(n=160, obs_dim=OBS, n_modes=Z, noise=0.05)
    data = dataset.transitions
    config, collapse = LatentConfig(epochs=3), CollapseConfig(window=5)
    singles, sinks = [], []
    for seed in SEEDS:  # guided: Eqs. 5, 6 and Eq. 10's weighted Eq. 9
        model, sink = variant_model(seed).double(), MemorySink()
        learn_latent_policy(
            model, data, config, collapse, seed=seed, sink=sink, callback=Callback(),
            log_every=5, guidance_labels=labels,
        )  # fmt: skip
        singles.append(model)
        sinks.append(sink)
    ensemble = LatentEnsemble([variant_model(seed) for seed in SEEDS]).double()
    members = [MemorySink() for _ in SEEDS]
    learn_latent_policy_ensemble(
        ensemble, data, config, collapse, seeds=SEEDS, sinks=members,
        callbacks=[Callback()] * len(SEEDS), log_every=5, guidance_labels=labels,
    )  # fmt: skip
    for i in range(len(SEEDS)):
        assert_same_points(sinks[i], members[i])
        assert_same_weights(singles[i], ensemble.member(i))
    # float32 on the CPU too: the compiled loop does not take this shape, torch does
    ensemble = LatentEnsemble([variant_model(seed) for seed in SEEDS])
    states = torch.randn(2, 5, OBS)
    assert ensemble.compiled_step(states, states, None, (1.0, 1.0, 0.0)) is None
    with torch.no_grad():
        logits, deltas = ensemble(states)
    expected = ensemble.member(1)(states[1])
    torch.testing.assert_close(logits[1], expected[0])
    torch.testing.assert_close(deltas[1], expected[1])


def test_a_variant_remaps_batched_as_single_runs() -> None:
    env, config = VARIANT.env, VARIANT.remap
    models = [variant_model(seed) for seed in (100, 101)]
    seeds = [[0, 100_003], [1, 7]]
    results = remap_batched(models, env, config, seeds, log_every=10)
    arns = [[r.arn for r in row] for row in results]
    finals = final_evaluation_batched(models, arns, env, 1, seeds=seeds)
    for m, model in enumerate(models):
        for r, seed in enumerate(seeds[m]):
            single = remap_actions(
                model, env, config, seed=seed, sink=MemorySink(), callback=Callback(),
                log_every=10,
            )  # fmt: skip
            assert isinstance(single.arn, ActionRemapper) and single.arn.head[-2] == "fc3"
            assert_same_run(results[m][r], single)
            assert finals[m][r] == final_evaluation(
                model, single.arn, env, 1, seed=seed, callback=Callback()
            )
    # the stacked forms' forward passes are the modules'
    stack, states = LatentStack(models), torch.randn(2, 3, OBS)
    logits, deltas = stack(states)
    for m, model in enumerate(models):
        want_logits, want_deltas = model(states[m])
        torch.testing.assert_close(logits[m], want_logits)
        torch.testing.assert_close(deltas[m], want_deltas)


@pytest.mark.slow  # compiles the C sources once more (seconds to a minute)
def test_the_compiled_loops_take_the_slope_from_its_one_definition(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, request: pytest.FixtureRequest
) -> None:
    """Another LeakyReLU slope in ilpo.networks.vector reaches the C loops too (they are
    compiled with it), so the compiled and the torch passes still agree."""
    if shutil.which(os.environ.get("CC", "cc")) is None:
        missing_service("no C compiler (cc): the compiled loops are optional")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))  # a build of its own
    monkeypatch.setattr(vector, "LEAKY_SLOPE", 0.05)
    monkeypatch.setattr(native, "LEAKY_SLOPE", 0.05)
    native.library.cache_clear()
    request.addfinalizer(native.library.cache_clear)
    assert native.library() is not None
    ensemble = LatentEnsemble.from_seeds([0, 1], OBS, Z)
    states = torch.randn(2, 6, OBS) * 3
    with torch.no_grad():
        compiled = ensemble(states)  # ilpo.native.latent_forward
        code = ensemble.encode(states)
        logits, deltas = ensemble.policy_logits(code), ensemble.predict_deltas(code)
    torch.testing.assert_close(compiled[0], logits, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(compiled[1], deltas, rtol=1e-5, atol=1e-5)
    torch.manual_seed(0)
    arns = ArnStack([ActionRemapper(OBS, Z, 5) for _ in range(4)])
    states, latents = torch.randn(4, 3, OBS) * 3, torch.randint(Z, (4, 3))
    with torch.no_grad():
        logits = arns(states, latents)
    assert logits.topk(2, dim=-1).values.diff(dim=-1).abs().min() > 1e-5  # no near tie
    assert torch.equal(arns.greedy_actions(states, latents), logits.argmax(dim=-1))

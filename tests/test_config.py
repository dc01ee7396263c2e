"""One frozen config per phase, with the paper's defaults."""

from __future__ import annotations

import pytest
from pydantic import ValidationError

from ilpo.config import RunConfig


def test_defaults_follow_the_paper() -> None:
    config = RunConfig()
    assert (config.pretrain.epochs, config.latent.epochs) == (20, 50)
    assert config.latent.batch_size == config.pretrain.batch_size == 32
    assert (config.latent.lr, config.latent.beta1) == (2e-4, 0.5)
    assert (config.remap.steps, config.remap.epsilon, config.remap.eval_every) == (1000, 0.2, 50)
    assert config.remap.lr == 2e-3
    assert config.dataset_size == 50_000 and config.noise == 0.2
    assert config.latents is None  # |Z| = number of real actions


def test_configs_are_frozen_and_reject_unknown_fields() -> None:
    config = RunConfig()
    with pytest.raises(ValidationError):
        config.seed = 3  # type: ignore[misc]
    with pytest.raises(ValidationError, match="extra"):
        RunConfig.model_validate({"sede": 1})


def test_latents_accepts_auto_and_integers_from_strings() -> None:
    assert RunConfig(latents="auto").latents == "auto"
    assert RunConfig.model_validate({"latents": "5"}).latents == 5
    assert RunConfig.model_validate({"latents": ""}).latents is None


def test_latents_paper_takes_table_2s_k_for_the_env_and_expert() -> None:
    from ilpo.running.pipeline import resolve_latents

    def k(env: str, expert: str) -> tuple[int, str]:
        config = RunConfig.model_validate({"env": env, "expert": expert, "latents": "Paper"})
        return resolve_latents(config, None, 3, None)

    assert k("MountainCar-v0", "deterministic") == (5, "paper")
    assert k("MountainCar-v0", "noisy") == (3, "paper")
    assert k("ilpo/Pong-v0", "noisy") == (8, "paper")
    # Table 2 has one row for Acrobot: it is the paper's |Z| for the noisy data too
    assert k("Acrobot-v1", "noisy") == (19, "paper")
    with pytest.raises(ValidationError, match=r"Table 2 lists no \|Z\| for ilpo/MountainCarStoch"):
        RunConfig(env="ilpo/MountainCarStochastic-v0", latents="paper")


def test_field_help_comes_from_docstrings() -> None:
    schema = RunConfig.model_json_schema()
    assert "Number of latent actions" in schema["properties"]["latents"]["description"]
    assert (
        "Environment steps" in schema["$defs"]["RemapConfig"]["properties"]["steps"]["description"]
    )

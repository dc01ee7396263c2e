"""Training a PPO expert with stable-baselines3 and RL Zoo's hyperparameters."""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ilpo.config import ExpertTrainConfig
from ilpo.environments.registry import env_info, expert_key
from ilpo.experts import PPO_HYPERPARAMS, expert_paths
from ilpo.experts.policy import ExpertPolicy
from ilpo.remapping.evaluate import run_episodes


def _schedule(value: Any) -> Any:
    if isinstance(value, str) and value.startswith("lin_"):
        start = float(value[4:])
        return lambda progress_remaining: progress_remaining * start
    return value


def train_expert(
    config: ExpertTrainConfig,
    directory: Path | None = None,
    log: Callable[[str], None] = print,
) -> dict[str, Any]:
    """Trains a PPO expert with RL Zoo hyperparameters and writes the shipped format."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.running_mean_std import RunningMeanStd
    from stable_baselines3.common.vec_env import VecNormalize

    key = expert_key(config.env)
    if key is None or key not in PPO_HYPERPARAMS:
        raise ValueError(f"no PPO hyperparameters for {config.env!r}")
    if key != config.env:
        log(f"{config.env} uses the expert of {key}; training that one")
    hp = dict(PPO_HYPERPARAMS[key])
    normalize = bool(hp.pop("normalize", False))
    n_envs = int(hp.pop("n_envs"))
    timesteps = int(config.timesteps or hp.pop("n_timesteps"))
    hp.pop("n_timesteps", None)
    for name in ("learning_rate", "clip_range"):
        if name in hp:
            hp[name] = _schedule(hp[name])

    torch.set_num_threads(1)
    venv = make_vec_env(key, n_envs=n_envs, seed=config.seed)
    if normalize:
        venv = VecNormalize(venv, norm_obs=True, norm_reward=False)
    model = PPO("MlpPolicy", venv, seed=config.seed, verbose=0, device="cpu", **hp)
    start = time.time()
    log(f"training PPO on {key} for {timesteps} steps ({n_envs} envs)")
    model.learn(total_timesteps=timesteps)
    train_seconds = time.time() - start

    info = env_info(key)
    obs_dim = int(math.prod(info.obs_shape))
    meta: dict[str, Any] = {
        "format": "ilpo-expert",
        "version": 1,
        "env_id": key,
        "algo": "PPO (stable-baselines3)",
        "obs_dim": obs_dim,
        "n_actions": info.n_actions,
        "hidden": [64, 64],
        "obs_mean": None,
        "obs_var": None,
        "clip_obs": 10.0,
        "seed": config.seed,
        "timesteps": timesteps,
        "hyperparameters": {k: str(v) for k, v in PPO_HYPERPARAMS[key].items()},
        "train_seconds": round(train_seconds, 1),
    }
    if normalize:
        assert isinstance(venv, VecNormalize)
        obs_rms = venv.obs_rms
        assert isinstance(obs_rms, RunningMeanStd)  # a Box observation, not a dict of them
        meta["obs_mean"] = obs_rms.mean.tolist()
        meta["obs_var"] = obs_rms.var.tolist()
        meta["clip_obs"] = float(venv.clip_obs)
    sb3_state = model.policy.state_dict()
    actor_state = {
        k: v.clone()
        for k, v in sb3_state.items()
        if k.startswith("mlp_extractor.policy_net.") or k.startswith("action_net.")
    }
    actor_state = {k.replace("mlp_extractor.", ""): v for k, v in actor_state.items()}
    policy = ExpertPolicy(
        obs_dim,
        info.n_actions,
        obs_mean=np.asarray(meta["obs_mean"]) if normalize else None,
        obs_var=np.asarray(meta["obs_var"]) if normalize else None,
        clip_obs=meta["clip_obs"],
    )
    missing = policy.load_state_dict(actor_state, strict=False)
    if missing.unexpected_keys or [k for k in missing.missing_keys if not k.startswith("obs_")]:
        raise RuntimeError(f"actor weights do not fit: {missing}")

    weights, meta_path = expert_paths(key, directory)
    weights.parent.mkdir(parents=True, exist_ok=True)
    torch.save(policy.state_dict(), weights)
    meta_path.write_text(json.dumps(meta, indent=2) + "\n")
    venv.close()

    returns = run_episodes(key, policy.act, config.eval_episodes, seed=10_000)
    mean, std = float(np.mean(returns)), float(np.std(returns))
    meta["deterministic_return"] = {
        "mean": round(mean, 2),
        "std": round(std, 2),
        "episodes": config.eval_episodes,
    }
    meta_path.write_text(json.dumps(meta, indent=2) + "\n")
    log(f"{key}: deterministic return {mean:.1f} +- {std:.1f} over {config.eval_episodes} episodes")
    return meta

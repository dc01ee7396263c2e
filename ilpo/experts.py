"""PPO experts: training with stable-baselines3, a small safe file format, and acting.

Training uses RL Zoo's tuned PPO hyperparameters. What is shipped is only the actor: the
policy MLP's weights (a torch state dict, loaded with ``weights_only=True``, never unpickled)
and a JSON file with the architecture and the observation normalisation of VecNormalize.
Acting and recording therefore need no stable-baselines3 at all.
"""

from __future__ import annotations

import hashlib
import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from ilpo.config import ExpertKind, ExpertTrainConfig
from ilpo.envs import env_info, expert_key
from ilpo.evaluate import run_episodes

ASSET_DIR = Path(__file__).parent / "assets" / "experts"

# RL Zoo (hyperparams/ppo.yml). "lin_x" means a linear schedule from x to 0.
PPO_HYPERPARAMS: dict[str, dict[str, Any]] = {
    "CartPole-v1": dict(
        n_envs=8, n_timesteps=100_000, n_steps=32, batch_size=256, gae_lambda=0.8,
        gamma=0.98, n_epochs=20, ent_coef=0.0, learning_rate="lin_0.001", clip_range="lin_0.2",
    ),
    "MountainCar-v0": dict(
        normalize=True, n_envs=16, n_timesteps=1_000_000, n_steps=16, gae_lambda=0.98,
        gamma=0.99, n_epochs=4, ent_coef=0.0,
    ),
    "Acrobot-v1": dict(
        normalize=True, n_envs=16, n_timesteps=1_000_000, n_steps=256, gae_lambda=0.94,
        gamma=0.99, n_epochs=4, ent_coef=0.0,
    ),
    "LunarLander-v3": dict(
        n_envs=16, n_timesteps=1_000_000, n_steps=1024, batch_size=64, gae_lambda=0.98,
        gamma=0.999, n_epochs=4, ent_coef=0.01,
    ),
    # Not in the zoo: tuned here (scripted opponent, +-10 per point).
    "ilpo/Pong-v0": dict(
        n_envs=8, n_timesteps=500_000, n_steps=256, batch_size=256, gae_lambda=0.95,
        gamma=0.99, n_epochs=10, ent_coef=0.01, learning_rate=3e-4,
    ),
}  # fmt: skip


class ExpertPolicy(nn.Module):
    """The actor of an SB3 ``MlpPolicy``: normalise, tanh MLP, action logits."""

    def __init__(
        self,
        obs_dim: int,
        n_actions: int,
        hidden: tuple[int, ...] = (64, 64),
        obs_mean: np.ndarray | None = None,
        obs_var: np.ndarray | None = None,
        clip_obs: float = 10.0,
        epsilon: float = 1e-8,
    ) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        width = obs_dim
        for h in hidden:
            layers += [nn.Linear(width, h), nn.Tanh()]
            width = h
        self.policy_net = nn.Sequential(*layers)
        self.action_net = nn.Linear(width, n_actions)
        normalize = obs_mean is not None and obs_var is not None
        mean = np.zeros(obs_dim) if obs_mean is None else obs_mean
        var = np.ones(obs_dim) if obs_var is None else obs_var
        self.register_buffer("obs_mean", torch.as_tensor(mean, dtype=torch.float32))
        self.register_buffer(
            "obs_std", torch.sqrt(torch.as_tensor(var, dtype=torch.float32) + epsilon)
        )
        self.normalize = normalize
        self.clip_obs = clip_obs

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        if self.normalize:
            obs = ((obs - self.obs_mean) / self.obs_std).clamp(-self.clip_obs, self.clip_obs)
        return self.action_net(self.policy_net(obs))

    @torch.no_grad()
    def act(self, obs: np.ndarray) -> int:
        """The mode of the action distribution (the deterministic expert)."""
        logits = self(torch.as_tensor(obs, dtype=torch.float32).unsqueeze(0))
        return int(logits.argmax(dim=1).item())


@dataclass(frozen=True)
class Expert:
    """A loaded expert and its metadata."""

    key: str
    policy: ExpertPolicy
    meta: dict[str, Any]

    def actor(self, kind: ExpertKind, noise: float, rng: np.random.Generator, n_actions: int):
        """A function obs -> action: the mode, or a uniform random action w.p. ``noise``."""

        def act(obs: np.ndarray) -> int:
            if kind == "noisy" and rng.random() < noise:
                return int(rng.integers(n_actions))
            return self.policy.act(obs)

        return act


def _asset_stem(key: str) -> str:
    return key.replace("/", "_")


def expert_paths(key: str, directory: Path | None = None) -> tuple[Path, Path]:
    base = (directory or ASSET_DIR) / _asset_stem(key)
    return base.with_suffix(".pt"), base.with_suffix(".json")


def expert_digest(env_id: str, directory: Path | None = None) -> str:
    """Short digest of the expert's weights file ('none' when there is none)."""
    key = expert_key(env_id)
    if key is None:
        return "none"
    weights, _ = expert_paths(key, directory)
    if not weights.exists():
        return "none"
    return hashlib.sha256(weights.read_bytes()).hexdigest()[:8]


def shipped_experts() -> list[dict[str, Any]]:
    """Metadata of every expert in the asset directory."""
    out = []
    for meta_path in sorted(ASSET_DIR.glob("*.json")):
        out.append(json.loads(meta_path.read_text()))
    return out


def load_expert(env_id: str, directory: Path | None = None) -> Expert:
    """The expert that plays ``env_id`` (stochastic variants share their base's expert)."""
    key = expert_key(env_id)
    if key is None:
        raise ValueError(f"no expert is shipped for {env_id!r}; pass a dataset file instead")
    weights, meta_path = expert_paths(key, directory)
    if not weights.exists() or not meta_path.exists():
        raise FileNotFoundError(
            f"expert for {key!r} not found at {weights}; "
            f"train it with `ilpo expert train --env {key}`"
        )
    meta = json.loads(meta_path.read_text())
    policy = ExpertPolicy(
        obs_dim=int(meta["obs_dim"]),
        n_actions=int(meta["n_actions"]),
        hidden=tuple(meta["hidden"]),
        obs_mean=np.asarray(meta["obs_mean"]) if meta.get("obs_mean") is not None else None,
        obs_var=np.asarray(meta["obs_var"]) if meta.get("obs_var") is not None else None,
        clip_obs=float(meta.get("clip_obs", 10.0)),
    )
    state = torch.load(weights, map_location="cpu", weights_only=True)
    policy.load_state_dict(state)
    policy.eval()
    return Expert(key=key, policy=policy, meta=meta)


def evaluate_expert(
    env_id: str,
    episodes: int = 20,
    seed: int = 10_000,
    kind: ExpertKind = "deterministic",
    noise: float = 0.2,
) -> tuple[float, float]:
    """Mean and standard deviation of the expert's return."""
    expert = load_expert(env_id)
    rng = np.random.default_rng(seed)
    act = expert.actor(kind, noise, rng, env_info(env_id).n_actions)
    returns = run_episodes(env_id, act, episodes, seed)
    return float(np.mean(returns)), float(np.std(returns))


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
        meta["obs_mean"] = venv.obs_rms.mean.tolist()
        meta["obs_var"] = venv.obs_rms.var.tolist()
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

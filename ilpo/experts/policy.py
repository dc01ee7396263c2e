"""Loading a shipped expert and acting with it: no stable-baselines3 needed."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from ilpo.environments.registry import env_info, expert_key
from ilpo.experts import ExpertKind, expert_paths
from ilpo.remapping.evaluate import run_episodes


class ExpertPolicy(nn.Module):
    """The actor of an SB3 ``MlpPolicy``: normalise, tanh MLP, action logits."""

    obs_mean: torch.Tensor  # buffers (register_buffer)
    obs_std: torch.Tensor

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

"""Acting and evaluating: episodes, the remapped latent agent, reference returns."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch

from ilpo.environments.observation import ObservationMap
from ilpo.environments.registry import env_info, make_env
from ilpo.networks.pixel import PixelActionRemapper, PixelLatentModel
from ilpo.networks.vector import ActionRemapper, LatentModel

Policy = Callable[[np.ndarray], int]


def run_episodes(
    env_id: str,
    act: Policy,
    episodes: int,
    seed: int,
    observation: ObservationMap | None = None,
) -> list[float]:
    """Returns of ``episodes`` episodes; episode k is reset with seed ``seed + k``.

    ``observation``: the run's observation map, applied to what ``act`` sees."""
    env = make_env(env_id, seed=seed, observation=observation)
    returns = []
    try:
        for k in range(episodes):
            obs, _ = env.reset(seed=seed + k)
            total, done = 0.0, False
            while not done:
                obs, reward, terminated, truncated, _ = env.step(act(obs))
                total += float(reward)
                done = terminated or truncated
            returns.append(total)
    finally:
        env.close()
    return returns


def random_return(env_id: str, episodes: int = 10, seed: int = 20_000) -> float:
    """Mean return of a uniform random policy: the lower reference line (paper Fig. 1a)."""
    rng = np.random.default_rng(seed)
    n = env_info(env_id).n_actions
    return float(np.mean(run_episodes(env_id, lambda _: int(rng.integers(n)), episodes, seed)))


def obs_tensor(obs: np.ndarray) -> torch.Tensor:
    """One observation as a model input row: vectors flat float32, image frames (H, W, C)
    kept as they are (uint8; the image models scale them)."""
    if np.ndim(obs) == 3:
        return torch.as_tensor(obs)
    return torch.as_tensor(obs, dtype=torch.float32).reshape(-1)


class LatentAgent:
    """The imitation policy: a = argmax_a ARN(s, argmax_z pi(z|s))."""

    def __init__(
        self,
        model: LatentModel | PixelLatentModel,
        arn: ActionRemapper | PixelActionRemapper,
    ) -> None:
        self.model = model
        self.arn = arn

    @torch.no_grad()
    def __call__(self, obs: np.ndarray) -> int:
        s = obs_tensor(obs)[None]
        z = self.model.greedy_latent(s)
        return int(self.arn(s, z).argmax(dim=1).item())

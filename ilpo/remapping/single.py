"""Action remapping (Edwards et al. 2019, Sec. 3.2): from latent to real actions, online.

The latent model is frozen. In each environment step the agent acts epsilon-greedily with
a = argmax_a ARN(s, argmax_z pi(z|s)), observes s', labels the transition with the latent
action that explains it best, z* = argmin_z ||s' - (s + G(s, z))||, stores (s, a, z*) and
takes one Adam step of cross-entropy on a replay batch. Every ``eval_every`` steps one greedy
episode (not counted in the budget, not stored) gives a point of the return curve.

``RemapConfig.protocol``: ``separate-eval`` evaluates in its own environment and resets the
training one only at episode ends; ``original`` does as the original ILPO's loop, which
evaluates in its training environment and then restarts it, so the ARN learns from segments of
at most ``eval_every`` steps from fresh starts: after each evaluation the training environment
is reset with ``restart_seed`` (the evaluation episode itself is reset with its own seed, so
playing it in the training environment or in a copy is the same episode).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F

from ilpo.config import RemapConfig
from ilpo.environments.observation import ObservationMap
from ilpo.environments.registry import env_info, make_env
from ilpo.networks.pixel import (
    PixelActionRemapper,
    PixelLatentModel,
    check_model_fits,
    latent_errors,
)
from ilpo.networks.vector import ActionRemapper, LatentModel
from ilpo.remapping.evaluate import LatentAgent, obs_tensor, run_episodes
from ilpo.training.adam import Adam
from ilpo.training.callbacks import Callback, check_step
from ilpo.training.sinks import MetricsSink

EVAL_SEED_OFFSET = 1_000_000  # greedy evaluation episodes never reuse training seeds


def eval_episode_seed(seed: int, step: int) -> int:
    """Reset seed of the greedy episode after ``step`` steps of remapping run ``seed``."""
    return EVAL_SEED_OFFSET + seed * 10_007 + step


def restart_seed(seed: int, step: int) -> int:
    """Reset seed of the training environment after the evaluation at ``step`` (``original``)."""
    return 3 * EVAL_SEED_OFFSET + seed * 10_007 + step


def final_episode_seed(seed: int, episode: int) -> int:
    """Reset seed of final greedy episode ``episode`` of remapping run ``seed``."""
    return 2 * EVAL_SEED_OFFSET + seed * 10_007 + episode


@dataclass(frozen=True)
class RemapResult:
    arn: ActionRemapper | PixelActionRemapper
    return_curve: list[tuple[int, float]]
    """(environment steps, greedy episode return)."""
    zstar_counts: list[int]
    train_episode_returns: list[float]


@torch.no_grad()
def label_latent(
    model: LatentModel | PixelLatentModel, state: torch.Tensor, next_state: torch.Tensor
) -> int:
    """z* = argmin_z ||s' - (s + G(s, z))||_2 for one transition (images: in code space)."""
    if isinstance(model, PixelLatentModel):
        return int(latent_errors(model, state[None], next_state[None])[0].argmin())
    predictions = model.predict_deltas(model.encode(state[None]))[0]  # (|Z|, D)
    errors = (next_state - state - predictions).pow(2).sum(dim=1)
    return int(errors.argmin())


def vector_arn(obs_dim: int, n_latents: int, n_actions: int, config: RemapConfig) -> ActionRemapper:
    """A fresh vector ARN of the configured shape (its initialisation draws from torch's RNG)."""
    return ActionRemapper(
        obs_dim,
        n_latents,
        n_actions,
        config.arn_width,
        encoder_layers=config.arn_encoder_layers,
        hidden=config.arn_hidden,
    )


def window_point(
    window_z: np.ndarray, window_loss: list[float], step: int, steps: int
) -> dict[str, float]:
    """A remapping run's metrics point for its last ``log_every`` steps: the z* shares, the
    mean ARN loss (once it trains) and the progress."""
    point = {f"remap/zstar/{z}": c / window_z.sum() for z, c in enumerate(window_z)}
    if window_loss:
        point["remap/loss"] = float(np.mean(window_loss))
    point["remap/progress"] = step / steps
    return point


def freeze(model: torch.nn.Module) -> None:
    model.eval()
    for p in model.parameters():
        p.requires_grad_(False)


def remap_actions(
    model: LatentModel | PixelLatentModel,
    env_id: str,
    config: RemapConfig,
    *,
    seed: int,
    sink: MetricsSink,
    callback: Callback,
    log_every: int,
    observation: ObservationMap | None = None,
) -> RemapResult:
    """Learns the ARN with ``config.steps`` environment steps; returns it and the curve.

    ``observation``: the run's observation map, applied in training and evaluation alike."""
    info = env_info(env_id)
    check_model_fits(model, info.obs_shape, env_id)
    freeze(model)
    torch.manual_seed(seed)  # the ARN's initialisation belongs to this remapping run
    obs_dim = int(np.prod(info.obs_shape))
    arn: ActionRemapper | PixelActionRemapper
    if info.pixels:
        arn = PixelActionRemapper(info.obs_shape, model.n_latents, info.n_actions)
    else:
        arn = vector_arn(obs_dim, model.n_latents, info.n_actions, config)
    optimizer = Adam(arn.parameters(), lr=config.lr)
    agent = LatentAgent(model, arn)
    rng = np.random.default_rng(seed)

    capacity = min(config.replay_size, max(config.steps, 1))
    # Frames stay uint8 in the replay buffer (16 KiB per Pong transition, not 64).
    buf_s = (
        torch.zeros((capacity, *info.obs_shape), dtype=torch.uint8)
        if info.pixels
        else torch.zeros((capacity, obs_dim))
    )
    buf_a = torch.zeros(capacity, dtype=torch.int64)
    buf_z = torch.zeros(capacity, dtype=torch.int64)
    size = 0
    zstar_counts = np.zeros(model.n_latents, dtype=np.int64)
    window_z = np.zeros(model.n_latents, dtype=np.int64)
    window_loss: list[float] = []
    curve: list[tuple[int, float]] = []
    episode_returns: list[float] = []

    def evaluate(step: int) -> None:
        arn.eval()
        (ret,) = run_episodes(
            env_id, agent, 1, seed=eval_episode_seed(seed, step), observation=observation
        )
        arn.train()
        curve.append((step, ret))
        sink.write(step, {"eval/return": ret})

    callback.on_phase_start("remap", config.steps)
    env = make_env(env_id, seed=seed, observation=observation)
    obs, _ = env.reset(seed=seed)
    episode_return = 0.0
    evaluate(0)
    try:
        for step in range(1, config.steps + 1):
            s = obs_tensor(obs)
            if rng.random() < config.epsilon:
                action = int(rng.integers(info.n_actions))
            else:
                arn.eval()
                action = agent(obs)
                arn.train()
            next_obs, reward, terminated, truncated, _ = env.step(action)
            episode_return += float(reward)
            s_next = obs_tensor(next_obs)
            z_star = label_latent(model, s, s_next)
            slot = (step - 1) % capacity
            buf_s[slot], buf_a[slot], buf_z[slot] = s, action, z_star
            size = min(size + 1, capacity)
            zstar_counts[z_star] += 1
            window_z[z_star] += 1

            if size >= config.batch_size:
                idx = torch.as_tensor(rng.integers(size, size=config.batch_size))
                loss = F.cross_entropy(arn(buf_s[idx], buf_z[idx]), buf_a[idx])
                optimizer.zero_grad(set_to_none=True)
                loss.backward()
                optimizer.step()
                window_loss.append(loss.item())

            if terminated or truncated:
                episode_returns.append(episode_return)
                sink.write(step, {"remap/episode_return": episode_return})
                obs, _ = env.reset()
                episode_return = 0.0
            else:
                obs = next_obs

            if step % log_every == 0 or step == config.steps:
                sink.write(step, window_point(window_z, window_loss, step, config.steps))
                window_z[:] = 0
                window_loss.clear()
            if step % config.eval_every == 0:
                evaluate(step)
                if config.protocol == "original":  # the cut segment is no episode return
                    obs, _ = env.reset(seed=restart_seed(seed, step))
                    episode_return = 0.0
            check_step(callback, "remap", step, config.steps)
    finally:
        env.close()
    callback.on_phase_end("remap")
    arn.eval()
    return RemapResult(arn, curve, zstar_counts.tolist(), episode_returns)


def final_evaluation(
    model: LatentModel | PixelLatentModel,
    arn: ActionRemapper | PixelActionRemapper,
    env_id: str,
    episodes: int,
    *,
    seed: int,
    callback: Callback,
    observation: ObservationMap | None = None,
) -> list[float]:
    """The greedy returns after the budget; their mean is the run's final return."""
    callback.on_phase_start("eval", episodes)
    agent = LatentAgent(model, arn)
    returns = []
    for k in range(episodes):
        episode_seed = final_episode_seed(seed, k)
        returns.extend(run_episodes(env_id, agent, 1, episode_seed, observation=observation))
        check_step(callback, "eval", k + 1, episodes)
    callback.on_phase_end("eval")
    return returns

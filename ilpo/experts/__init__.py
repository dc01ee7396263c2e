"""PPO experts: a small safe file format, the shipped ones, and where they live.

What is shipped is only the actor of a stable-baselines3 PPO policy: the MLP's weights (a
torch state dict, loaded with ``weights_only=True``, never unpickled) and a JSON file with
the architecture and the observation normalisation of VecNormalize. This module needs no
torch (the service lists experts from it); ``ilpo.experts.policy`` loads and acts,
``ilpo.experts.ppo`` trains with RL Zoo's tuned hyperparameters.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any, Literal

from ilpo.environments.registry import expert_key

ExpertKind = Literal["deterministic", "noisy"]
"""deterministic: the mode of the shipped expert's policy; noisy: a uniform random action with
probability ``noise`` (``RunConfig.expert``)."""

ASSET_DIR = Path(__file__).resolve().parent.parent / "assets" / "experts"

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
    # Not in the zoo: the paper's Pong with the settings of ours, at a budget that fits a few
    # minutes of one core (the studio's 2-core machine is shared).
    "ilpo/Wimblepong-v0": dict(
        n_envs=8, n_timesteps=500_000, n_steps=256, batch_size=256, gae_lambda=0.95,
        gamma=0.99, n_epochs=10, ent_coef=0.01, learning_rate=3e-4,
    ),
}  # fmt: skip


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
    """Metadata of every expert in the asset directory (unreadable files are skipped)."""
    out = []
    for meta_path in sorted(ASSET_DIR.glob("*.json")):
        try:
            meta = json.loads(meta_path.read_text())
        except (OSError, ValueError):
            continue
        meta["weights_present"] = meta_path.with_suffix(".pt").exists()
        out.append(meta)
    return out

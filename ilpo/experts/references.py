"""Reference returns (expert, noisy expert, random) and the paper-calibrated noise level.

Every normalised score divides by the gap between the expert's and the random policy's return,
so those references need more than a handful of episodes: ``reference`` plays ``episodes``
(default 100) seeded episodes once per (environment, expert weights, policy, noise) and caches
the returns, their mean and a 95 % interval (Student t) as JSON under the data directory's
``references/``; later runs reuse the file.

``calibrated_noise`` finds the random-action probability at which our deterministic expert,
made noisy, scores the paper's noisy return (``PAPER_NOISY_RETURNS``: Sec. 4.1 gives -186 for
MountainCar, against -105 deterministic): a bisection on the mean return over ``episodes``
seeded episodes, every candidate played with the same episode seeds and the same action-noise
seed (common random numbers, so the mean falls with the noise almost monotonically). The result
is reproducible from its seed and cached like the references.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from ilpo.environments.registry import env_info, expert_key, vector_twin
from ilpo.experts import ASSET_DIR, expert_digest
from ilpo.paths import data_dir

ReferencePolicy = Literal["deterministic", "noisy", "random"]
REFERENCE_EPISODES = 100
REFERENCE_SEED = 30_000
CALIBRATION_SEED = 40_000

SHIPPED_CALIBRATIONS = ASSET_DIR.parent / "calibration"
"""Calibrations computed once and shipped (``ilpo noise-calibrate``), keyed like the cache."""

#: The noisy expert's return the paper reports (Sec. 4.1, Fig. 1a: 20 % random actions).
PAPER_NOISY_RETURNS: dict[str, float] = {"MountainCar-v0": -186.0}


@dataclass(frozen=True)
class Reference:
    env_id: str
    policy: str
    noise: float
    episodes: int
    seed: int
    expert: str
    """Digest of the expert's weights ('none' for the random policy)."""
    mean: float
    ci95: float
    """Half-width of the 95 % interval of the mean (Student t)."""
    returns: tuple[float, ...]


def _t95(n: int) -> float:
    from scipy.stats import t

    return float(t.ppf(0.975, n - 1)) if n > 1 else math.inf


def mean_interval(returns: list[float]) -> tuple[float, float]:
    """Mean and the half-width of its 95 % interval."""
    x = np.asarray(returns, dtype=np.float64)
    if len(x) < 2:
        return float(x.mean()), math.inf
    return float(x.mean()), _t95(len(x)) * float(x.std(ddof=1)) / math.sqrt(len(x))


def _play(
    env_id: str, policy: ReferencePolicy, noise: float, episodes: int, seed: int
) -> list[float]:
    from ilpo.remapping.evaluate import run_episodes

    n = env_info(env_id).n_actions
    rng = np.random.default_rng(seed + 31_337)
    if policy == "random":
        return run_episodes(vector_twin(env_id), lambda _: int(rng.integers(n)), episodes, seed)
    from ilpo.experts.policy import load_expert

    act = load_expert(env_id).actor(policy, noise, rng, n)
    # The expert acts on vector states: a pixel env's reference is its vector twin's.
    return run_episodes(vector_twin(env_id), act, episodes, seed)


def _write(path: Path, payload: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(f".{os.getpid()}.tmp")
    tmp.write_text(json.dumps(payload, indent=1) + "\n")
    tmp.replace(path)  # atomic: a concurrent reader sees the old file or the whole new one


def reference(
    env_id: str,
    policy: ReferencePolicy,
    noise: float = 0.2,
    episodes: int = REFERENCE_EPISODES,
    seed: int = REFERENCE_SEED,
    root: Path | None = None,
) -> Reference:
    """The cached reference return of ``policy`` in ``env_id`` (computed on first use)."""
    if policy != "random" and expert_key(env_id) is None:
        raise ValueError(f"no expert is shipped for {env_id!r}")
    digest = "none" if policy == "random" else expert_digest(env_id)
    noise = noise if policy == "noisy" else 0.0
    name = f"{env_id.replace('/', '_')}-{policy}-noise{noise:g}-{digest}-n{episodes}-seed{seed}"
    path = (root or data_dir()) / "references" / f"{name}.json"
    if path.exists():
        data = json.loads(path.read_text())
        return Reference(**{**data, "returns": tuple(data["returns"])})
    returns = _play(env_id, policy, noise, episodes, seed)
    mean, ci = mean_interval(returns)
    ref = Reference(env_id, policy, noise, episodes, seed, digest, mean, ci, tuple(returns))
    _write(path, asdict(ref))
    return ref


@dataclass(frozen=True)
class Calibration:
    env_id: str
    target: float
    noise: float
    mean: float
    """The noisy expert's mean return at ``noise`` over ``episodes`` episodes."""
    ci95: float
    episodes: int
    seed: int
    expert: str
    steps: tuple[tuple[float, float], ...]
    """(noise, mean return) of every bisection step, in order."""


def check_paper_noise(env_id: str) -> None:
    """Raises ValueError (one line) where the paper gives no noisy return for ``env_id``."""
    if env_id not in PAPER_NOISY_RETURNS:
        known = ", ".join(PAPER_NOISY_RETURNS)
        raise ValueError(
            f"noise 'paper': the paper reports no noisy expert return for {env_id}; "
            f"it does for {known}"
        )


def calibrated_noise(
    env_id: str,
    episodes: int = REFERENCE_EPISODES,
    seed: int = CALIBRATION_SEED,
    iterations: int = 10,
    root: Path | None = None,
) -> Calibration:
    """The noise level at which our expert scores the paper's noisy return (cached)."""
    check_paper_noise(env_id)
    target = PAPER_NOISY_RETURNS[env_id]
    digest = expert_digest(env_id)
    name = f"{env_id.replace('/', '_')}-{digest}-n{episodes}-seed{seed}-it{iterations}.json"
    path = (root or data_dir()) / "calibration" / name
    for known in (SHIPPED_CALIBRATIONS / name, path):  # the shipped one first: no replay
        if known.exists():
            data = json.loads(known.read_text())
            return Calibration(**{**data, "steps": tuple(tuple(s) for s in data["steps"])})
    lo, hi = 0.0, 1.0
    steps: list[tuple[float, float]] = []
    best: tuple[float, float, float] | None = None  # (|mean - target|, noise, mean)
    for _ in range(iterations):
        mid = (lo + hi) / 2
        mean = float(np.mean(_play(env_id, "noisy", mid, episodes, seed)))
        steps.append((mid, mean))
        if best is None or abs(mean - target) < best[0]:
            best = (abs(mean - target), mid, mean)
        if mean > target:  # still too good: more noise
            lo = mid
        else:
            hi = mid
    assert best is not None
    _, noise, _ = best
    mean, ci = mean_interval(_play(env_id, "noisy", noise, episodes, seed))
    cal = Calibration(env_id, target, noise, mean, ci, episodes, seed, digest, tuple(steps))
    _write(path, asdict(cal))
    return cal

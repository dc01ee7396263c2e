"""Does the action move the mode prior's clusters? (issue 27: why C2 needs opposite setups)

For every state of a recorded MountainCar dataset it steps the environment from that state
with each action, maps s and each s' into the run's observation space, takes the prior's
points (the deltas, with the run's prior features) and asks which of the dataset's k Ward
clusters (their centroids) each delta is nearest to. Printed per setting: the share of
states where the nearest cluster depends on the action. A mode prior whose clusters the
action cannot move gives ILPO-MP labels that say little about the action (paper-setup-notes
section 5: 6.7 % on raw deltas at k = 5, 54 % on standardised deltas).

    PYTHONPATH=. .venv/bin/python experiments/action_clusters.py [--expert noisy:0.4531] [--k 3 5]
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path

import gymnasium as gym
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from k_grid import dataset_config

from ilpo.data.datasets import get_dataset, observe_transitions
from ilpo.data.pixels import prior_points
from ilpo.environments.observation import ObservationMap
from ilpo.experts.normalization import observation_map
from ilpo.priors import Dendrogram, prior_features

Featurise = Callable[[np.ndarray, np.ndarray], np.ndarray]

ENV = "MountainCar-v0"
SETTINGS = (("raw", "raw"), ("raw", "standardized"), ("expert", "raw"), ("standardized", "raw"))
"""(observation space, prior features) pairs, as a run's settings write them."""


def successors(states: np.ndarray) -> np.ndarray:
    """s' of every state under every action: shape (actions, n, dims), from the environment's
    own step (MountainCar is deterministic given its state)."""
    env = gym.make(ENV).unwrapped
    env.reset(seed=0)
    n_actions = int(env.action_space.n)  # type: ignore[attr-defined]
    out = np.empty((n_actions, *states.shape), dtype=np.float64)
    for i, s in enumerate(states):
        for a in range(n_actions):
            env.state = np.array(s, dtype=np.float64)  # type: ignore[attr-defined]
            out[a, i] = env.step(a)[0]
    return out


def action_moves_cluster(
    states: np.ndarray,
    nexts: np.ndarray,
    labels: np.ndarray,
    points: np.ndarray,
    featurise: Featurise,
) -> float:
    """Share of states whose nearest cluster centroid differs between actions."""
    k = int(labels.max()) + 1
    centroids = np.stack([points[labels == c].mean(axis=0) for c in range(k)])
    nearest = []
    for s_next in nexts:
        p = featurise(states, s_next)
        d = ((p[:, None, :] - centroids[None, :, :]) ** 2).sum(axis=2)
        nearest.append(d.argmin(axis=1))
    stack = np.stack(nearest)
    return float((stack != stack[0]).any(axis=0).mean())


def featuriser(obs_map: ObservationMap | None, features: str, base: np.ndarray) -> Featurise:
    """The prior's points of hypothetical (s, s') pairs, as the run makes them from the
    dataset's (standardized features: scaled by the dataset's deltas, not these)."""
    mean, std = base.mean(axis=0), base.std(axis=0)
    std = np.where(std > 0, std, 1.0)

    def featurise(s: np.ndarray, s_next: np.ndarray) -> np.ndarray:
        a = s if obs_map is None else obs_map.apply(s)
        b = s_next if obs_map is None else obs_map.apply(s_next)
        delta = np.asarray(b - a, dtype=np.float64)
        return delta if features == "raw" else (delta - mean) / std

    return featurise


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--expert", default="deterministic", help="as a sweep writes it")
    parser.add_argument("--k", type=int, nargs="+", default=[3, 5])
    args = parser.parse_args(argv)
    dataset, _, _ = get_dataset(dataset_config(ENV, args.expert))
    raw = dataset.transitions
    nexts = successors(raw.states.astype(np.float64))
    print(f"{ENV} {args.expert}: {len(raw)} states, {len(nexts)} actions each")
    for observation, features in SETTINGS:
        obs_map = observation_map(observation, ENV, raw.states)
        data = observe_transitions(raw, obs_map)
        base = np.asarray(prior_points(data), dtype=np.float64)
        points = prior_features(base, features, data.states)
        featurise = featuriser(obs_map, features, base)
        tree = Dendrogram(points)
        shares = {
            k: action_moves_cluster(raw.states, nexts, tree.cut(k), points, featurise)
            for k in args.k
        }
        text = ", ".join(f"k = {k}: {100 * v:.1f} %" for k, v in shares.items())
        print(f"  observation {observation:<12} prior features {features:<12} {text}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

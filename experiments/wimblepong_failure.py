"""Why does every method fail from the deterministic Wimblepong expert's data? (issue 27, C5)

The quick C5 sweep learns healthy latent models from both datasets, yet from the deterministic
expert's data every method wins about 2 % of its points and from the noisy expert's about 50 %.
The hypothesis: a ball tracker's states are narrow, and a policy fitted to them meets states it
never saw once it plays. This script tests it without ILPO, with the actions ILPO never sees:

- behavioural cloning (a supervised MLP on the recorded (state, action) pairs, an upper bound of
  what imitation from these states can do) on each dataset, several seeds;
- each clone plays greedy episodes (one point each, +10 or -10), batched in the vectorised game;
- on the states the clone visits: how often it agrees with the expert's own action, against its
  agreement on the dataset it was fitted to (covariate shift shows as a drop), and how far those
  states lie from the nearest dataset state, against the dataset's own nearest-neighbour
  distances (a share beyond their 95th percentile is "unseen").

If the deterministic expert's clone also fails and its visited states are unseen, the data, not
ILPO, is what C5 lacks. Output: ``experiments/results/wimblepong-failure/clone.json``.

``--run DIR [DIR ...]`` takes trained runs instead (``ilpo run`` directories: latent_model.pt,
arn.pt, summary.json) and splits each policy a = ARN(s, argmax_z pi(z|s)) in two. Only the
paddle's move depends on the action (0 stay, 1 up, 2 down: 9 px a step, 0.09 of the observation),
so an *oracle remap* reads each latent's action off the generator, the action whose paddle move
is nearest G(s, z)'s. On the dataset's states it reports how often the latent policy's choice,
read by the oracle, is the expert's action (is the latent policy right?) and how often the ARN
agrees with the oracle (is the remapping right?); then both policies play. Output:
``experiments/results/wimblepong-failure/runs.json``.

``--prior`` asks whether the mode prior's clusters follow the action at all
(``results/wimblepong-failure/prior.json``).

    PYTHONPATH=. .venv/bin/python experiments/wimblepong_failure.py [--seeds 3] [--episodes 200]
    PYTHONPATH=. .venv/bin/python experiments/wimblepong_failure.py --run DIR [DIR ...]
    PYTHONPATH=. .venv/bin/python experiments/wimblepong_failure.py --prior
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch
from torch import nn

from ilpo.config import DatasetConfig, ExpertKind, RunConfig
from ilpo.data.datasets import Dataset, get_dataset
from ilpo.diagnostics.probe import discrete_mutual_information
from ilpo.environments.registry import env_info
from ilpo.environments.vector import make_vector_env
from ilpo.environments.wimblepong import FRAME_SKIP, HEIGHT, PADDLE_SPEED
from ilpo.experts.policy import load_expert
from ilpo.networks.vector import ActionRemapper, LatentModel
from ilpo.paper.tables import PAPER_PONG
from ilpo.remapping.single import remap_actions, vector_arn
from ilpo.stats import seed_stats
from ilpo.training.callbacks import Callback
from ilpo.training.sinks import NullSink

sys.path.insert(0, str(Path(__file__).resolve().parent))  # action_clusters, beside this script
OUT = Path(__file__).resolve().parent / "results" / "wimblepong-failure"
EXPERTS: tuple[tuple[ExpertKind, float], ...] = (("deterministic", 0.0), ("noisy", 0.2))
HIDDEN = 64
EPOCHS = 30
BATCH = 256
UNSEEN_QUANTILE = 0.95
BUDGET_REPEATS = 2


def recorded(env_id: str, kind: ExpertKind, noise: float, size: int) -> Dataset:
    """The sweeps' recording of this expert (dataset seed 0)."""
    config = DatasetConfig(env=env_id, expert=kind, noise=noise or 0.2, size=size, seed=0)
    return get_dataset(config)[0]


def fit_clone(states: np.ndarray, actions: np.ndarray, n_actions: int, seed: int) -> nn.Module:
    """A two-layer MLP fitted to (state, action) by cross-entropy (Adam, EPOCHS epochs)."""
    torch.manual_seed(seed)
    net = nn.Sequential(
        nn.Linear(states.shape[1], HIDDEN),
        nn.ReLU(),
        nn.Linear(HIDDEN, HIDDEN),
        nn.ReLU(),
        nn.Linear(HIDDEN, n_actions),
    )
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    x = torch.as_tensor(states, dtype=torch.float32)
    y = torch.as_tensor(actions, dtype=torch.int64)
    gen = torch.Generator().manual_seed(seed)
    for _ in range(EPOCHS):
        for idx in torch.randperm(len(x), generator=gen).split(BATCH):
            opt.zero_grad()
            nn.functional.cross_entropy(net(x[idx]), y[idx]).backward()
            opt.step()
    return net.eval()


@torch.no_grad()
def greedy(net: nn.Module, states: np.ndarray) -> np.ndarray:
    return net(torch.as_tensor(states, dtype=torch.float32)).argmax(dim=1).numpy()


@torch.no_grad()
def play(net: nn.Module, env_id: str, episodes: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Greedy returns of ``episodes`` episodes at once, and every state the clone acted in."""
    env = make_vector_env(env_id, episodes)
    try:
        obs, _ = env.reset(seed=[seed + k for k in range(episodes)])  # type: ignore[arg-type]
        returns = np.zeros(episodes)
        running = np.ones(episodes, dtype=bool)
        visited = []
        while running.any():
            visited.append(obs[running].copy())
            obs, rewards, terminated, truncated, _ = env.step(greedy(net, obs))
            returns[running] += rewards[running]
            running &= ~(terminated | truncated)
    finally:
        env.close()
    return returns, np.concatenate(visited)


def nearest_distances(
    queries: np.ndarray, points: np.ndarray, skip_self: bool = False
) -> np.ndarray:
    """Euclidean distance of each query to its nearest point (the second nearest where the
    queries are the points themselves), in chunks so the distance matrix stays small."""
    p = torch.as_tensor(points, dtype=torch.float32)
    out = []
    for chunk in torch.as_tensor(queries, dtype=torch.float32).split(1024):
        d = torch.cdist(chunk, p)
        out.append(d.topk(2 if skip_self else 1, largest=False).values[:, -1])
    return torch.cat(out).numpy()


def unseen_share(visited: np.ndarray, data: np.ndarray, rng: np.random.Generator) -> dict:
    """How far visited states lie from the data, in the data's standardised units: the share
    beyond the data's own 95th-percentile nearest-neighbour distance."""
    mean, std = data.mean(axis=0), data.std(axis=0) + 1e-8
    z_data, z_vis = (data - mean) / std, (visited - mean) / std
    sample = z_data[rng.choice(len(z_data), min(5_000, len(z_data)), replace=False)]
    own = nearest_distances(sample, z_data, skip_self=True)
    probe = z_vis[rng.choice(len(z_vis), min(5_000, len(z_vis)), replace=False)]
    theirs = nearest_distances(probe, z_data)
    limit = float(np.quantile(own, UNSEEN_QUANTILE))
    return {
        "data_nn_p95": limit,
        "visited_nn_median": float(np.median(theirs)),
        "unseen_share": float(np.mean(theirs > limit)),
    }


def run(seeds: int, episodes: int, size: int, env_id: str = PAPER_PONG, log=print) -> dict:
    expert = load_expert(env_id)
    rng = np.random.default_rng(0)
    result: dict = {"env": env_id, "seeds": seeds, "episodes": episodes, "size": size, "data": {}}
    returns, _ = play(expert.policy, env_id, episodes, 50_000)
    result["expert"] = {"return": float(returns.mean()), "points_won": float(np.mean(returns > 0))}
    log(f"expert: {json.dumps(result['expert'])}")
    for kind, noise in EXPERTS:
        dataset = recorded(env_id, kind, noise, size)
        states, actions = dataset.transitions.states, dataset.actions
        assert actions is not None and dataset.metadata.n_actions is not None
        expert_labels = greedy(expert.policy, states)  # the expert's mode, not the noisy action
        rows = []
        for seed in range(seeds):
            start = time.perf_counter()
            net = fit_clone(states, actions, dataset.metadata.n_actions, seed)
            returns, visited = play(net, env_id, episodes, 50_000 + 1000 * seed)
            row = {
                "seed": seed,
                "return": float(returns.mean()),
                "points_won": float(np.mean(returns > 0)),
                "agree_on_data": float(np.mean(greedy(net, states) == expert_labels)),
                "agree_on_visited": float(
                    np.mean(greedy(net, visited) == greedy(expert.policy, visited))
                ),
                "visited_states": len(visited),
                **unseen_share(visited, states, rng),
            }
            rows.append(row)
            log(f"{kind} seed {seed}: {json.dumps(row)} ({time.perf_counter() - start:.0f} s)")
        stats = seed_stats([r["return"] for r in rows])
        result["data"][kind] = {
            "noise": noise,
            "recorded_return_mean": dataset.metadata.episode_return_mean,
            "state_std": dataset.transitions.states.std(axis=0).tolist(),
            "return_ci95": None if stats is None else stats.mean.ci95,
            "rows": rows,
        }
    return result


# ----------------------------------------------------------------------------- trained runs

_STEP = 2 * PADDLE_SPEED * FRAME_SKIP / HEIGHT  # px per frame x frames, mapped by 2 v / H
PADDLE_MOVES = np.array([0.0, -_STEP, _STEP])
"""The paddle's observed move under stay, up, down (0.09 of the observation)."""


class Composed(nn.Module):
    """a = remap(s, argmax_z pi(z|s)) as one network of states -> action scores, for ``play``."""

    def __init__(self, model: LatentModel, remap) -> None:
        super().__init__()
        self.model, self.remap = model, remap

    def forward(self, states: torch.Tensor) -> torch.Tensor:
        return self.remap(states, self.model.greedy_latent(states))


def oracle_actions(model: LatentModel, states: torch.Tensor, latents: torch.Tensor) -> torch.Tensor:
    """Each (state, latent)'s action: the one whose paddle move is nearest the generator's."""
    with torch.no_grad():
        deltas = model.predict_deltas(model.encode(states))
    deltas = deltas.reshape(len(states), model.n_latents, -1)
    paddle = deltas[torch.arange(len(states)), latents, 0]
    return (paddle[:, None] - torch.as_tensor(PADDLE_MOVES, dtype=torch.float32)).abs().argmin(1)


def oracle_scores(model: LatentModel):
    def scores(states: torch.Tensor, latents: torch.Tensor) -> torch.Tensor:
        return nn.functional.one_hot(oracle_actions(model, states, latents), len(PADDLE_MOVES))

    return scores


def load_run(directory: Path) -> tuple[RunConfig, LatentModel, ActionRemapper]:
    summary = json.loads((directory / "summary.json").read_text())
    config = RunConfig.model_validate(summary["config"])
    info = env_info(config.env)
    n_latents = int(summary["latents"])
    model = LatentModel(info.obs_shape[0], n_latents, **config.network.model_dump())
    model.load_state_dict(torch.load(directory / "latent_model.pt", weights_only=True))
    arn = vector_arn(info.obs_shape[0], n_latents, info.n_actions, config.remap)
    arn.load_state_dict(torch.load(directory / "arn.pt", weights_only=True))
    return config, model.eval(), arn.eval()


@torch.no_grad()
def diagnose_run(directory: Path, episodes: int, budgets: Sequence[int] = (), log=print) -> dict:
    config, model, arn = load_run(directory)
    expert = load_expert(config.env)
    dataset, _, _ = get_dataset(config.dataset_config())
    states = torch.as_tensor(dataset.transitions.states, dtype=torch.float32)
    expert_actions = expert.policy(states).argmax(1)
    z = model.greedy_latent(states)
    oracle = oracle_actions(model, states, z)
    learned = arn(states, z).argmax(1)
    # each latent's action by the oracle on every state: does a latent mean one action?
    meanings = torch.stack(
        [oracle_actions(model, states, torch.full_like(z, k)) for k in range(model.n_latents)]
    )
    row = {
        "run": str(directory),
        "method": config.method,
        "expert": config.expert,
        "seed": config.seed,
        "latents": model.n_latents,
        "latent_use": torch.bincount(z, minlength=model.n_latents).div(len(z)).tolist(),
        "latent_meaning": [
            torch.bincount(m, minlength=len(PADDLE_MOVES)).div(len(z)).tolist() for m in meanings
        ],
        "expert_action_share": torch.bincount(expert_actions, minlength=3).div(len(z)).tolist(),
        "oracle_agrees_with_expert": float((oracle == expert_actions).float().mean()),
        "arn_agrees_with_oracle": float((learned == oracle).float().mean()),
        "arn_agrees_with_expert": float((learned == expert_actions).float().mean()),
        "arn_action_share": torch.bincount(learned, minlength=3).div(len(z)).tolist(),
    }
    # The ARN's labels: z* = argmin_z ||s' - (s + G(s, z))|| over every dimension (the remap
    # loop's), and over the paddle alone; does the label's action (oracle) equal the one taken?
    taken = torch.as_tensor(dataset.actions)
    nexts = torch.as_tensor(dataset.transitions.next_states, dtype=torch.float32)
    deltas = model.predict_deltas(model.encode(states)).reshape(len(states), model.n_latents, -1)
    errors = (nexts - states)[:, None, :] - deltas
    for name, dims in (("zstar", slice(None)), ("paddle_zstar", slice(0, 1))):
        z_star = errors[:, :, dims].pow(2).sum(-1).argmin(1)
        row[f"{name}_action_matches"] = float(
            (oracle_actions(model, states, z_star) == taken).float().mean()
        )
    # how much the latents' predictions differ where the action cannot reach (the ball)
    row["paddle_spread"] = float(deltas[:, :, 0].std(1).mean())
    row["ball_spread"] = float(deltas[:, :, 2:].std(1).mean())
    for name, remap in (("arn", arn), ("oracle", oracle_scores(model))):
        returns, _ = play(Composed(model, remap), config.env, episodes, 50_000)
        row[f"{name}_return"] = float(returns.mean())
        row[f"{name}_points_won"] = float(np.mean(returns > 0))
    # the remapping again at larger budgets (fresh ARNs, the run's own remapping settings)
    row["budgets"] = []
    for steps in budgets:
        remap = config.remap.model_copy(update={"steps": steps})
        for repeat in range(BUDGET_REPEATS):
            with torch.enable_grad():
                fresh = remap_actions(
                    model, config.env, remap, seed=config.seed + 97 * repeat,
                    sink=NullSink(), callback=Callback(), log_every=config.log_every,
                )  # fmt: skip
            net = fresh.arn.eval()
            returns, _ = play(Composed(model, net), config.env, episodes, 50_000)
            row["budgets"].append(
                {
                    "steps": steps,
                    "repeat": repeat,
                    "arn_agrees_with_oracle": float(
                        (net(states, z).argmax(1) == oracle).float().mean()
                    ),
                    "return": float(returns.mean()),
                    "points_won": float(np.mean(returns > 0)),
                }
            )
            log(f"  remap {steps} steps, repeat {repeat}: {json.dumps(row['budgets'][-1])}")
    log(json.dumps(row))
    return row


# ----------------------------------------------------------------------------- the mode prior


def prior_rows(size: int, env_id: str = PAPER_PONG, log=print) -> list[dict]:
    """Does the mode prior's clustering follow the action? For each dataset (|Z| from Table 2)
    and prior features: the share of states whose nearest Ward cluster depends on the action
    (``action_clusters.action_moves_cluster``; s' under each action is the recorded one with
    the paddle moved by that action, the rest of the step does not depend on it) and
    I(cluster; action) / H(action) over the recorded pairs."""
    from action_clusters import action_moves_cluster, featuriser

    from ilpo.data.pixels import prior_points
    from ilpo.paper.tables import PAPER_LATENTS
    from ilpo.priors import Dendrogram, prior_features

    rows = []
    for kind, noise in EXPERTS:
        dataset = recorded(env_id, kind, noise, size)
        t, actions = dataset.transitions, dataset.actions
        assert actions is not None
        k = PAPER_LATENTS[(env_id, kind)]
        base = np.asarray(prior_points(t), dtype=np.float64)
        states = t.states.astype(np.float64)
        nexts = np.repeat(t.next_states.astype(np.float64)[None], len(PADDLE_MOVES), axis=0)
        nexts[:, :, 0] = np.clip(states[None, :, 0] + PADDLE_MOVES[:, None], -1.0, 1.0)
        for features in ("raw", "standardized"):
            points = prior_features(base, features, t.states)
            labels = Dendrogram(points).cut(k)

            row = {
                "expert": kind,
                "k": k,
                "features": features,
                "action_moves_cluster": action_moves_cluster(
                    states, nexts, labels, points, featuriser(None, features, base)
                ),
                "label_action_information": discrete_mutual_information(labels, actions)
                / discrete_mutual_information(actions, actions),
            }
            rows.append(row)
            log(json.dumps(row))
    return rows


def _write(path: Path, result: dict | list) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(result, indent=1) + "\n")
    print(f"wrote {path}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--episodes", type=int, default=200)
    parser.add_argument("--size", type=int, default=50_000)
    parser.add_argument("--run", type=Path, nargs="+", help="diagnose these trained runs")
    parser.add_argument(
        "--budgets", type=int, nargs="*", default=[], help="remap again with these step budgets"
    )
    parser.add_argument("--prior", action="store_true", help="the mode prior's clusters")
    parser.add_argument("--out", type=Path, default=OUT)
    args = parser.parse_args(argv)
    if args.prior:
        _write(args.out / "prior.json", prior_rows(args.size))
    elif args.run:
        done = [d for d in args.run if (d / "arn.pt").exists() and (d / "summary.json").exists()]
        for d in sorted(set(args.run) - set(done)):
            print(f"{d}: not finished, skipped")
        rows = [diagnose_run(d, args.episodes, args.budgets) for d in done]
        _write(args.out / "runs.json", rows)
    else:
        _write(args.out / "clone.json", run(args.seeds, args.episodes, args.size))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

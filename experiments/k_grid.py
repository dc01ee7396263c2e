"""ILPO-MP's final return against |Z| = k: the ground truth the cluster-count criteria are
scored against (issue 15; docs/analysis.md, "Choosing k").

For every (environment, expert) it runs one resumable ``ilpo sweep`` of ILPO-MP over a grid of
k: a spread over 2..20, the number of actions, the paper's Table 2 k and the k that the
transitions-vs-clusters argmin (Sec. 6.3) selects on the same dataset. Each sweep writes
``experiments/results/k-grid-<env>-<expert>/sweep.json``; a stopped run resumes where it
stopped (finished members are kept). ``experiments/k_selection.py`` turns these into the
return-vs-k and regret tables.

Protocols (state which one a table comes from):
- quick: 3 seeds x 5 remaps, latent learning 10 epochs, pre-training 5 epochs, the paper's
  50,000 transitions (a fifth of the paper's latent budget, a quarter of its pre-training);
- paper: 5 seeds x 25 remaps at the paper's budgets (50 + 20 epochs);
- paper-budget: 3 seeds x 5 remaps at the paper's budgets (MountainCar is flat at -200 for
  every k at the quick budgets, so its grid needs the paper's epochs).

Setups (what the runs see beside the budgets):
- as-written: raw observations, the paper's environments and experts (the default);
- favoured: the setup issue 27's fidelity ablation favours, ``--observation expert`` (the
  expert's VecNormalize statistics) with the noisy expert at the noise that scores the
  paper's noisy return (``noisy:0.4531``), on MountainCar, at the paper-budget protocol.
  Its sweeps are ``k-grid-<env>-<expert>-favoured``.

    .venv/bin/python experiments/k_grid.py [--protocol quick] [--only LunarLander-v3:deterministic]
    .venv/bin/python experiments/k_grid.py --setup favoured [--workers 2]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ilpo.config import DatasetConfig
from ilpo.data.datasets import Transitions, get_dataset, observe_transitions
from ilpo.data.pixels import prior_points
from ilpo.diagnostics.selection import select_latents
from ilpo.environments.registry import env_info
from ilpo.experts.normalization import observation_map
from ilpo.paper.tables import OUR_PONG, PAPER_LATENTS
from ilpo.sweeps.runner import SweepConfig, finalize_sweep, read_sweep, run_sweep

ROOT = Path(__file__).resolve().parent / "results"
GRID = (2, 3, 4, 6, 8, 12, 20)
"""The spread over 2..20 (LunarLander and CartPole, the first ones run, also have k = 16: a
sweep keeps the k list it started with, read back from its sweep.json)."""
#: The (env, expert) pairs of Table 2 that the grid covers, in run order (Pong noisy is left
#: out: one Pong is enough at this cost; it is our variant, run before the paper's Pong was
#: here); their k come from the paper's Table 2 (ilpo.paper.tables).
PAPER_K: dict[tuple[str, str], int] = {
    key: PAPER_LATENTS[key]
    for key in (
        ("LunarLander-v3", "deterministic"),
        (OUR_PONG, "deterministic"),
        ("Acrobot-v1", "deterministic"),
        ("MountainCar-v0", "deterministic"),
        ("MountainCar-v0", "noisy"),
        ("CartPole-v1", "deterministic"),
    )
}
PROTOCOLS: dict[str, dict[str, Any]] = {
    "quick": {
        "seeds": 3,
        "remaps": 5,
        "run": {"latent": {"epochs": 10}, "pretrain": {"epochs": 5}},
    },
    "paper": {"seeds": 5, "remaps": 25, "run": {}},
    "paper-budget": {"seeds": 3, "remaps": 5, "run": {}},
}


@dataclass(frozen=True)
class Setup:
    """What a grid's runs see beside the protocol's budgets."""

    name: str
    what: str
    """The setting, as the docs' tables state it."""
    targets: dict[tuple[str, str], int]
    """(env, expert as the sweep writes it) -> the paper's Table 2 k, in run order."""
    run: dict[str, Any] = field(default_factory=dict)
    """RunConfig fields (nested as in a run's config) on top of the protocol's."""
    protocol: str | None = None
    """The protocol it always runs at (None: ``--protocol``)."""
    grid: tuple[int, ...] = GRID

    def dirname(self, env: str, expert: str, protocol: str) -> str:
        """The grid's sweep directory under experiments/results."""
        name = slug(env, expert)
        if self.name != "as-written":
            return f"{name}-{self.name}"
        return name if protocol == "quick" else f"{name}-{protocol}"


#: The noise at which the MountainCar expert scores the paper's noisy return (-186; issue 27,
#: ``noise=paper``), as the fidelity experiment's favoured setup writes it.
FAVOURED_NOISY = "noisy:0.4531"
SETUPS: dict[str, Setup] = {
    "as-written": Setup("as-written", "raw observations", PAPER_K),
    "favoured": Setup(
        "favoured",
        "`--observation expert`, the noisy expert at noise 0.4531 (the paper's noisy return), "
        "references from 100 episodes",
        {
            ("MountainCar-v0", "deterministic"): PAPER_K[("MountainCar-v0", "deterministic")],
            ("MountainCar-v0", FAVOURED_NOISY): PAPER_K[("MountainCar-v0", "noisy")],
        },
        {"observation": "expert", "reference_episodes": 100},
        "paper-budget",
        # Every k an action-free criterion picks on its datasets (2, 3, 5, 8, 20), the paper's
        # 5 and 3, ILPO's 3 and 12 between: a smaller grid, as each k costs the paper's epochs.
        (2, 3, 5, 8, 12, 20),
    ),
}


def dataset_config(env: str, expert: str) -> DatasetConfig:
    """The recorded dataset of ``expert`` as a sweep writes it (``noisy:0.4531``)."""
    kind, _, noise = expert.partition(":")
    return DatasetConfig(env=env, expert=kind, **({"noise": float(noise)} if noise else {}))  # type: ignore[arg-type]


def slug(env: str, expert: str) -> str:
    return f"k-grid-{env.replace('/', '_')}-{expert.replace(':', '')}"


def observed_points(transitions: Transitions, env: str, observation: str = "raw") -> np.ndarray:
    """What the mode prior clusters, in the run's observation space (as the pipeline maps it)."""
    obs_map = observation_map(observation, env, transitions.states)
    return prior_points(observe_transitions(transitions, obs_map))


def points_of(env: str, expert: str, observation: str = "raw") -> np.ndarray:
    """``observed_points`` of the run's own dataset (recorded if missing)."""
    dataset, _, _ = get_dataset(dataset_config(env, expert))
    return observed_points(dataset.transitions, env, observation)


def grid_for(env: str, expert: str, out: Path, setup: Setup) -> tuple[list[int], int]:
    """The k to run and the argmin-selected k among them (a started sweep keeps its k)."""
    # The k ``--latents auto`` chose before issue 15 (the argmin), on the run's own dataset.
    selected = select_latents(points_of(env, expert, setup.run.get("observation", "raw")))
    previous = read_sweep(out)
    if previous is not None:
        return [k for k in previous.config.latents_of("ilpo-mp") if isinstance(k, int)], selected
    extra = {env_info(env).n_actions, selected}
    if (env, expert) in setup.targets:
        extra.add(setup.targets[(env, expert)])
    return sorted(set(setup.grid) | extra), selected


def sweep_config(env: str, expert: str, protocol: str, ks: list[int], setup: Setup) -> SweepConfig:
    spec = PROTOCOLS[protocol]
    label = protocol if setup.name == "as-written" else f"{setup.name}, {protocol}"
    return SweepConfig.model_validate(
        {
            "name": f"ILPO-MP return vs k, {env} {expert} ({label})",
            "env": env,
            "methods": ["ilpo-mp"],
            "experts": [expert],
            "seeds": spec["seeds"],
            "remaps": spec["remaps"],
            "latents": {"ilpo-mp": ks},
            "run": {**spec["run"], **setup.run},
        }
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--protocol", choices=sorted(PROTOCOLS), default="quick")
    parser.add_argument("--setup", choices=sorted(SETUPS), default="as-written")
    parser.add_argument("--only", nargs="*", metavar="ENV:EXPERT", help="a subset of the setup's")
    parser.add_argument("--workers", type=int, default=1)
    args = parser.parse_args(argv)
    setup = SETUPS[args.setup]
    protocol = setup.protocol or args.protocol
    targets = list(setup.targets)
    if args.only:
        targets = [(env, expert) for env, _, expert in (i.partition(":") for i in args.only)]
    for env, expert in targets:
        out = ROOT / setup.dirname(env, expert, protocol)
        ks, selected = grid_for(env, expert, out, setup)
        config = sweep_config(env, expert, protocol, ks, setup)
        print(f"[k-grid] {env} {expert}: k = {ks} -> {out}", flush=True)
        t0 = time.perf_counter()
        run_sweep(config, out, workers=args.workers)
        summary = finalize_sweep(config, out)  # committable without metrics.jsonl
        done = sum(m.status == "succeeded" for m in summary.members)
        record = {
            "env": env,
            "expert": expert,
            "protocol": protocol,
            "setup": setup.name,
            "k": ks,
            "selected_k": selected,
            "paper_k": setup.targets.get((env, expert)),
            "seconds": round(time.perf_counter() - t0, 1),
        }
        (out / "k_grid.json").write_text(json.dumps(record, indent=1) + "\n")
        print(f"[k-grid] {env} {expert}: {done}/{len(summary.members)} members succeeded "
              f"in {time.perf_counter() - t0:.0f} s", flush=True)  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())

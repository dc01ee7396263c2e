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
- paper: 5 seeds x 25 remaps at the paper's budgets (50 + 20 epochs).

    .venv/bin/python experiments/k_grid.py [--protocol quick] [--only LunarLander-v3:deterministic]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

from ilpo.config import DatasetConfig
from ilpo.data.datasets import get_dataset
from ilpo.data.pixels import prior_points
from ilpo.diagnostics.selection import select_latents
from ilpo.environments.registry import env_info
from ilpo.paper.claims import PAPER_TABLE2
from ilpo.sweeps.runner import SweepConfig, finalize_sweep, read_sweep, run_sweep

ROOT = Path(__file__).resolve().parent / "results"
GRID = (2, 3, 4, 6, 8, 12, 20)
"""The spread over 2..20 (LunarLander and CartPole, the first ones run, also have k = 16: a
sweep keeps the k list it started with, read back from its sweep.json)."""
#: The (env, expert) pairs of Table 2 that the grid covers, in run order (Pong noisy is left
#: out: one Pong is enough at this cost); their k come from the paper's Table 2 (ilpo.paper.claims).
PAPER_K: dict[tuple[str, str], int] = {
    key: PAPER_TABLE2[key]
    for key in (
        ("LunarLander-v3", "deterministic"),
        ("ilpo/Pong-v0", "deterministic"),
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
}


def slug(env: str, expert: str) -> str:
    return f"k-grid-{env.replace('/', '_')}-{expert}"


def selected_k(env: str, expert: str) -> int:
    """The k ``--latents auto`` chose before issue 15 (the argmin), on the run's own dataset."""
    dataset, _, _ = get_dataset(DatasetConfig(env=env, expert=expert))
    return select_latents(prior_points(dataset.transitions))


def grid_for(env: str, expert: str, out: Path) -> tuple[list[int], int]:
    """The k to run and the argmin-selected k among them (a started sweep keeps its k)."""
    selected = selected_k(env, expert)
    previous = read_sweep(out)
    if previous is not None:
        return [int(k) for k in previous.config.latents["ilpo-mp"]], selected
    extra = {env_info(env).n_actions, selected}
    if (env, expert) in PAPER_K:
        extra.add(PAPER_K[(env, expert)])
    return sorted(set(GRID) | extra), selected


def sweep_config(env: str, expert: str, protocol: str, ks: list[int]) -> SweepConfig:
    spec = PROTOCOLS[protocol]
    return SweepConfig(
        name=f"ILPO-MP return vs k, {env} {expert} ({protocol})",
        env=env,
        methods=["ilpo-mp"],
        experts=[expert],
        seeds=spec["seeds"],
        remaps=spec["remaps"],
        latents={"ilpo-mp": ks},
        run=spec["run"],
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--protocol", choices=sorted(PROTOCOLS), default="quick")
    parser.add_argument("--only", nargs="*", metavar="ENV:EXPERT", help="a subset of PAPER_K")
    parser.add_argument("--workers", type=int, default=1)
    args = parser.parse_args(argv)
    targets = list(PAPER_K)
    if args.only:
        targets = [tuple(item.split(":", 1)) for item in args.only]  # type: ignore[misc]
    for env, expert in targets:
        out = ROOT / slug(env, expert)
        if args.protocol != "quick":
            out = out.with_name(f"{out.name}-{args.protocol}")
        ks, selected = grid_for(env, expert, out)
        config = sweep_config(env, expert, args.protocol, ks)
        print(f"[k-grid] {env} {expert}: k = {ks} -> {out}", flush=True)
        t0 = time.perf_counter()
        run_sweep(config, out, workers=args.workers)
        summary = finalize_sweep(config, out)  # committable without metrics.jsonl
        done = sum(m.status == "succeeded" for m in summary.members)
        record = {
            "env": env,
            "expert": expert,
            "protocol": args.protocol,
            "k": ks,
            "selected_k": selected,
            "paper_k": PAPER_K.get((env, expert)),
            "seconds": round(time.perf_counter() - t0, 1),
        }
        (out / "k_grid.json").write_text(json.dumps(record, indent=1) + "\n")
        print(f"[k-grid] {env} {expert}: {done}/{len(summary.members)} members succeeded "
              f"in {time.perf_counter() - t0:.0f} s", flush=True)  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())

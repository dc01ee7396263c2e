"""Table 1 and the chosen number of latent actions for the shipped experts, next to the paper.

For every paper environment whose expert is in ilpo/assets/experts, records (or reuses from the
data directory's cache, ``ILPO_DATA_DIR``) the deterministic and the noisy dataset and runs the
analysis of ``ilpo analyze`` on it. Prints a Markdown table; ``--json`` also stores the rows.

    ILPO_DATA_DIR=/tmp/ilpo-data python experiments/analysis_table.py
    python experiments/analysis_table.py --envs CartPole-v1 MountainCar-v0 --size 20000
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
from ilpo.diagnostics.selection import AnalysisConfig, analyze_dataset
from ilpo.environments.registry import expert_key
from ilpo.experts import expert_paths
from ilpo.paper.claims import PAPER_TABLE1, PAPER_TABLE2

DEFAULT_ENVS = tuple(PAPER_TABLE1)  # the paper's environments (its Pong: Wimblepong)


def expert_available(env: str) -> bool:
    key = expert_key(env)
    return key is not None and all(p.exists() for p in expert_paths(key))


def analyse(env: str, expert: str, size: int, seed: int, paper_samples: int) -> dict[str, Any]:
    t0 = time.perf_counter()
    config = DatasetConfig(env=env, expert=expert, size=size, seed=seed)
    dataset, path, recorded = get_dataset(config)
    full = analyze_dataset(dataset, AnalysisConfig(heatmap_samples=0, pca_samples=0))
    row: dict[str, Any] = {
        "env": env,
        "expert": expert,
        "path": str(path),
        "recorded": recorded,
        "size": len(dataset),
        "expert_return": dataset.metadata.episode_return_mean,
        "table1": full["table1"],
        "chosen_k": full["selection"]["chosen_k"],
        "min_transitions_vs_clusters": full["clusterability"]["min_disparity"],
        "clusterable": full["clusterability"]["clusterable"],
        "curves": {key: full["selection"][key] for key in (
            "k", "transitions_vs_clusters", "states_vs_clusters", "clusters_vs_actions")},
        "timings_s": full["timings_s"],
    }  # fmt: skip
    if paper_samples and paper_samples < len(dataset):
        sub = analyze_dataset(
            dataset,
            AnalysisConfig(heatmap_samples=0, pca_samples=0, max_samples=paper_samples, seed=seed),
        )
        row["table1_paper_samples"] = sub["table1"]
        row["chosen_k_paper_samples"] = sub["selection"]["chosen_k"]
    row["seconds"] = round(time.perf_counter() - t0, 1)
    return row


def _f(value: float | None, digits: int = 3) -> str:
    return "-" if value is None else f"{max(value, 0.0):.{digits}f}"


def markdown(rows: list[dict[str, Any]], paper_samples: int) -> str:
    sub = f" @{paper_samples}" if paper_samples else ""
    head = (
        "| env | expert | return | state-action (paper) | transition-action (paper) "
        f"| state-action{sub} | transition-action{sub} | chosen k (paper Table 2) "
        f"| k{sub} | min trans-clusters | clusterable |"
    )
    lines = [head, "|" + "---|" * 11]
    for r in rows:
        p1 = PAPER_TABLE1.get(r["env"]) if r["expert"] == "deterministic" else None
        p2 = PAPER_TABLE2.get((r["env"], r["expert"]))
        t1 = r["table1"] or {}
        ts = r.get("table1_paper_samples") or {}
        ret = "-" if r["expert_return"] is None else f"{r['expert_return']:.1f}"
        lines.append(
            f"| {r['env']} | {r['expert']} | {ret} "
            f"| {_f(t1.get('state_action'))} ({'-' if p1 is None else p1[0]}) "
            f"| {_f(t1.get('transition_action'), 4)} ({'-' if p1 is None else p1[1]}) "
            f"| {_f(ts.get('state_action'))} | {_f(ts.get('transition_action'), 4)} "
            f"| {r['chosen_k']} ({'-' if p2 is None else p2}) "
            f"| {r.get('chosen_k_paper_samples', '-')} "
            f"| {_f(r['min_transitions_vs_clusters'])} | {'yes' if r['clusterable'] else 'no'} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--envs", nargs="+", default=list(DEFAULT_ENVS))
    parser.add_argument("--experts", nargs="+", default=["deterministic", "noisy"])
    parser.add_argument("--size", type=int, default=50_000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--paper-samples", type=int, default=5000,
        help="also Table 1 on a seeded subset of this many transitions (the paper's 5,000); 0: off",
    )  # fmt: skip
    parser.add_argument("--json", type=Path, default=None, help="write the rows to this file")
    args = parser.parse_args(argv)

    rows = []
    for env in args.envs:
        if not expert_available(env):
            print(f"skipping {env}: no expert in ilpo/assets/experts yet", file=sys.stderr)
            continue
        for expert in args.experts:
            row = analyse(env, expert, args.size, args.seed, args.paper_samples)
            print(
                f"{env} {expert}: k={row['chosen_k']} table1={row['table1']} ({row['seconds']} s)",
                file=sys.stderr,
                flush=True,
            )
            rows.append(row)
    print(markdown(rows, args.paper_samples))
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Re-runs the action remapping of finished runs R times each (the paper: 25 per latent policy).

Loads each run's frozen latent model and runs R fresh remappings and greedy evaluations,
so the final return of a latent policy is no longer the luck of one remapping. Prints one
line per run and the mean +- std per (method, expert).

    .venv/bin/python experiments/remap_again.py experiments/results/mountaincar --repeats 10
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import statistics
from pathlib import Path
from typing import Any


def _remap(job: tuple[str, int]) -> dict[str, Any]:
    import torch

    from ilpo.config import RunConfig
    from ilpo.networks.vector import LatentModel
    from ilpo.running.pipeline import evaluate_repeats, remap_repeats
    from ilpo.summary import read_summary
    from ilpo.training.callbacks import Callback
    from ilpo.training.sinks import NullSink

    run_dir, repeats = Path(job[0]), job[1]
    summary = read_summary((run_dir / "summary.json").read_text())
    values = dict(summary.config or {})
    values["remap"] = {**values["remap"], "repeats": repeats}
    config = RunConfig.model_validate(values)
    torch.set_num_threads(1)
    state = torch.load(run_dir / "latent_model.pt", weights_only=True)
    obs_dim, n_latents = state["gen_out.weight"].shape[0], state["policy_head.weight"].shape[0]
    model = LatentModel(obs_dim, n_latents)
    model.load_state_dict(state)
    results, seeds = remap_repeats(model, config, NullSink(), Callback())
    out = evaluate_repeats(model, config, results, seeds, NullSink(), Callback())
    per_run = [r.final_return for r in out["remap_runs"]]
    record = {
        "run": run_dir.name,
        "method": config.method,
        "expert": config.expert,
        "seed": config.seed,
        "latents": n_latents,
        "collapsed": None if summary.collapse is None else summary.collapse.collapsed,
        "single_remap_return": summary.final_return,
        "repeats": repeats,
        "mean_return": out["final_return"],
        "remap_returns": per_run,
        "best_remap": max(per_run),
    }
    (run_dir / f"remap-x{repeats}.json").write_text(json.dumps(record, indent=2) + "\n")
    return record


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("results", nargs="+", help="experiment folders of paper_runs.py")
    parser.add_argument("--repeats", type=int, default=10)
    parser.add_argument("--jobs", type=int, default=2)
    args = parser.parse_args()
    runs = sorted(
        str(p.parent)
        for folder in args.results
        for p in Path(folder).glob("*/latent_model.pt")
        if (p.parent / "summary.json").exists()
    )
    with mp.get_context("spawn").Pool(args.jobs) as pool:
        records = []
        for r in pool.imap(_remap, [(run, args.repeats) for run in runs]):
            records.append(r)
            returns = " ".join(f"{v:.0f}" for v in r["remap_returns"])
            print(
                f"{r['run']:<32} |Z|={r['latents']} collapsed={r['collapsed']!s:<5} "
                f"mean over {r['repeats']} remaps {r['mean_return']:8.1f} "
                f"(single {r['single_remap_return']:.1f}; each: {returns})",
                flush=True,
            )
    groups: dict[tuple[str, str, int], list[float]] = {}
    for r in records:
        groups.setdefault((r["method"], r["expert"], r["latents"]), []).append(r["mean_return"])
    print(f"\n{'method':<8} {'expert':<13} {'|Z|':>3} {'mean return over seeds':>24}")
    for (method, expert, latents), values in sorted(groups.items()):
        std = statistics.pstdev(values) if len(values) > 1 else 0.0
        mean = statistics.mean(values)
        print(f"{method:<8} {expert:<13} {latents:>3} {mean:14.1f} +- {std:5.1f}")


if __name__ == "__main__":
    main()

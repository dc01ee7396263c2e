"""Multi-seed experiments at the paper's budgets, as in Sec. 5 (Figs. 1, 5, 8).

Runs every (method, expert, seed) combination for one environment in parallel worker
processes and prints one line per run and the mean +- std per method and expert: the final
return (mean of 10 greedy episodes after 1,000 remapping steps), the collapse verdict and the
unique latent actions per batch (the mean over the first 17% of latent learning, Fig. 1b, and
at the end).

    .venv/bin/python experiments/paper_runs.py --env CartPole-v1 --methods ilpo ilpo-mp \
        --experts deterministic --seeds 0 1 2 --out experiments/results/cartpole
    .venv/bin/python experiments/paper_runs.py --env MountainCar-v0 --methods ilpo ilpo-mp \
        --latents ilpo-mp=auto --seeds 0 1 2 3 4 --out experiments/results/mountaincar
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import statistics
import time
from pathlib import Path
from typing import Any

from ilpo.config import RunConfig
from ilpo.summary import read_summary
from ilpo.training.sinks import read_jsonl


def _run_one(job: dict[str, Any]) -> dict[str, Any]:
    from ilpo.running.pipeline import run_pipeline

    config = RunConfig.model_validate(job["config"])
    out = Path(job["out"])
    summary_path = out / "summary.json"
    if summary_path.exists() and not job["force"]:
        summary = read_summary(summary_path.read_text())
    else:
        summary = run_pipeline(config, out)
    rows = read_jsonl(out / "metrics.jsonl")
    unique = [
        r["latent/unique_latents"] for r in rows if r.get("latent/unique_latents") is not None
    ]
    early = unique[: max(1, int(0.17 * len(unique)))]
    return {
        "method": config.method,
        "expert": config.expert,
        "seed": config.seed,
        "latents": summary.latents,
        "final_return": summary.final_return,
        "expert_return": summary.expert_return,
        "random_return": summary.random_return,
        "collapsed": None if summary.collapse is None else summary.collapse.collapsed,
        "unique_early": statistics.mean(early) if early else None,
        "unique_final": unique[-1] if unique else None,
        "seconds": (summary.timings or {}).get("total"),
        "out": str(out),
    }


def _latents_overrides(items: list[str]) -> dict[str, str]:
    out = {}
    for item in items:
        method, _, value = item.partition("=")
        out[method] = value
    return out


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--env", required=True)
    parser.add_argument("--methods", nargs="+", default=["ilpo", "ilpo-mp"])
    parser.add_argument("--experts", nargs="+", default=["deterministic"])
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    parser.add_argument("--latents", nargs="*", default=[], help="METHOD=VALUE, e.g. ilpo-mp=auto")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--out", required=True)
    parser.add_argument(
        "--force", action="store_true", help="rerun runs that already have a summary"
    )
    parser.add_argument(
        "--set", nargs="*", default=[], help="extra RunConfig JSON fields, key=value"
    )
    args = parser.parse_args()

    overrides = _latents_overrides(args.latents)
    extra = {k: json.loads(v) for k, v in (s.split("=", 1) for s in args.set)}
    jobs = []
    for method in args.methods:
        for expert in args.experts:
            for seed in args.seeds:
                values: dict[str, Any] = {
                    "env": args.env,
                    "method": method,
                    "expert": expert,
                    "seed": seed,
                    **extra,
                }
                if method in overrides:
                    values["latents"] = overrides[method]
                config = RunConfig.model_validate(values)
                out = Path(args.out) / f"{method}-{expert}-seed{seed}"
                jobs.append(
                    {"config": config.model_dump(mode="json"), "out": str(out), "force": args.force}
                )

    # Record (and cache) each dataset once before the workers start, so they never race.
    from ilpo.data.datasets import get_dataset

    for expert in args.experts:
        get_dataset(RunConfig(env=args.env, expert=expert).dataset_config())

    start = time.time()
    ctx = mp.get_context("spawn")
    with ctx.Pool(args.jobs) as pool:
        results = []
        for result in pool.imap(_run_one, jobs):
            results.append(result)
            print(
                f"{result['method']:<8} {result['expert']:<13} seed {result['seed']}: "
                f"|Z|={result['latents']} final return {result['final_return']:8.1f}  "
                f"unique latents early {result['unique_early']:.2f} "
                f"final {result['unique_final']:.0f}  "
                f"collapsed={result['collapsed']}  ({result['seconds']:.0f}s)",
                flush=True,
            )
    print(f"\n{args.env}: {len(results)} runs in {time.time() - start:.0f}s")
    print(
        f"expert return {results[0]['expert_return']}, random return {results[0]['random_return']}"
    )
    groups: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for r in results:
        groups.setdefault((r["method"], r["expert"]), []).append(r)
    print(
        f"{'method':<8} {'expert':<13} {'final return':>20} {'collapsed':>10} {'unique early':>13}"
    )
    for (method, expert), rs in groups.items():
        returns = [r["final_return"] for r in rs]
        std = statistics.pstdev(returns) if len(returns) > 1 else 0.0
        collapsed = sum(bool(r["collapsed"]) for r in rs)
        early = statistics.mean(r["unique_early"] for r in rs)
        print(
            f"{method:<8} {expert:<13} {statistics.mean(returns):12.1f} +- {std:5.1f} "
            f"{collapsed:>6}/{len(rs):<3} {early:>13.2f}"
        )
    Path(args.out).mkdir(parents=True, exist_ok=True)
    (Path(args.out) / "results.json").write_text(json.dumps(results, indent=2) + "\n")


if __name__ == "__main__":
    main()

"""MountainCar deterministic ILPO latent phases with every collapse signal logged.

The protocol's runs (``ilpo sweep``) may predate the window signals; this trains the same
configuration (MountainCar-v0, deterministic expert, 50,000 transitions, dataset seed 0,
|Z| = 3 actions, paper optimizer) for the first ``--epochs`` latent epochs of several seeds
as one batched group (``ilpo.running.group.run_group``), without remapping, so that
``experiments/collapse_lead.py`` can compare all signals with the unique-latent threshold:

    python experiments/collapse_signal_runs.py --seeds 0-5 --epochs 3 --out /tmp/mc-signals
    python experiments/collapse_lead.py /tmp/mc-signals/seed-*/
    python experiments/collapse_signal_runs.py --method ilpo-mp --pretrain-epochs 2 --out /tmp/mp
"""

from __future__ import annotations

import argparse
from pathlib import Path

from ilpo.config import RunConfig
from ilpo.running.group import run_group


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", default="0-5", help="a range a-b or a comma-separated list")
    parser.add_argument("--epochs", type=int, default=3, help="latent epochs (paper: 50)")
    parser.add_argument("--method", default="ilpo", choices=["ilpo", "ilpo-mp", "guided"])
    parser.add_argument("--pretrain-epochs", type=int, default=20, help="ILPO-MP, guided")
    parser.add_argument("--out", default="/tmp/mc-signals")
    args = parser.parse_args(argv)
    if "-" in args.seeds:
        first, last = (int(x) for x in args.seeds.split("-"))
        seeds = list(range(first, last + 1))
    else:
        seeds = [int(x) for x in args.seeds.split(",")]
    config = RunConfig(
        env="MountainCar-v0",
        method=args.method,
        expert="deterministic",
        pretrain={"epochs": args.pretrain_epochs},
        latent={"epochs": args.epochs},
        remap={"steps": 0, "final_episodes": 1},
    )
    outs = [Path(args.out) / f"seed-{s}" for s in seeds]
    for summary, seed in zip(run_group(config, seeds, outs), seeds, strict=True):
        verdict = summary.collapse
        state = verdict.state if verdict else "-"
        print(f"seed {seed}: {state}, alarm at {verdict.alarm_step if verdict else '-'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

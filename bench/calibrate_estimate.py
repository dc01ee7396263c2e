"""The default rates of ``app.estimate`` (``DEFAULT_RATES``): a calibration of this machine.

    python bench/calibrate_estimate.py                 # CartPole, 5,000 transitions, S = 4
    python bench/calibrate_estimate.py --env MountainCar-v0 --size 5000 --seeds 4

Runs one single ILPO-MP run (``run_pipeline``) and one group of ``--seeds`` seeds
(``run_group``, the batched ensemble a sweep's group trains) of the same config in a temp data
directory, and prints each phase's measured seconds, its work (``app.estimate.Budget.work``)
and the rates as the ``DEFAULT_RATES`` literal to paste. The dataset is recorded by the first
run (its dataset phase is the recording rate) and read from the cache by the group. The
overhead rate is 1 / (a worker's start: ``python -c 'import torch, ilpo.running.pipeline'``).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from app.estimate import DEFAULT_RATES, TIMED, Budget
from ilpo.config import RunConfig


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--env", default="CartPole-v1")
    parser.add_argument("--size", type=int, default=5000)
    parser.add_argument("--seeds", type=int, default=4)
    args = parser.parse_args()

    from ilpo.running.group import run_group
    from ilpo.running.pipeline import run_pipeline

    config = RunConfig.model_validate(
        {
            "env": args.env,
            "method": "ilpo-mp",
            "latents": 3,
            "dataset_size": args.size,
            "pretrain": {"epochs": 4},
            "latent": {"epochs": 6},
            "remap": {"steps": 1000, "eval_every": 100, "final_episodes": 5},
            "log_every": 20,
        }
    )
    start = time.perf_counter()
    subprocess.run(
        [sys.executable, "-c", "import torch, ilpo.running.pipeline"], check=True, timeout=600
    )
    worker_start = time.perf_counter() - start
    rates: dict[str, dict[str, float]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        single = run_pipeline(config, root / "single", data_root=root)
        seeds = list(range(args.seeds))
        group = run_group(config, seeds, [root / f"seed-{s}" for s in seeds], data_root=root)[0]
    for engine, summary, members, recorded in (
        ("single", single, 1, True),
        ("batched", group, args.seeds, False),
    ):
        timings = summary.timings or {}
        work = Budget.of(config, summary.dataset.size if summary.dataset else None).work(
            members, recorded
        )
        out: dict[str, float] = {k: v for k, v in DEFAULT_RATES[engine].items()}  # type: ignore[index]
        print(f"{engine} ({members} member{'s' if members > 1 else ''}):")
        for phase in TIMED:
            seconds = timings.get(phase)
            if seconds and work[phase] > 0:
                out[phase] = round(work[phase] / seconds, 3)
                rate = f"{out[phase]:10.3f}/s"
                print(f"  {phase:<10} {seconds:8.2f} s  {work[phase]:10.0f} work  {rate}")
        out["dataset"] = rates.get("single", out)["dataset"]
        out["overhead"] = round(1 / worker_start, 3)
        rates[engine] = out
    print(f"worker start {worker_start:.2f} s")
    print("DEFAULT_RATES =", json.dumps(rates, indent=4))


if __name__ == "__main__":
    main()

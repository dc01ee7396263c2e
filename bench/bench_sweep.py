"""Training the seeds of one group together (ilpo.ensemble, ilpo.group) vs one by one.

For one 12-seed group (MountainCar-v0, ILPO, |Z| = 3, the deterministic expert's data) it
measures in the same run, on one core (torch threads 1, one process):

1. latent learning: the ensemble's throughput in seed-steps/s (``--steps`` steps of batch 32
   for each seed) against the same seeds trained one by one with ``learn_latent_policy``;
   target >= 2.5x;
2. end to end at tiny budgets: ``run_group`` against ``run_pipeline`` once per seed (the
   remapping stage still runs member by member, so this ratio is lower).

The machine may be shared: the load average is printed with the figures.

    .venv/bin/python bench/bench_sweep.py [--seeds 12] [--steps 600] [--skip-e2e]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import torch

from ilpo.callbacks import Callback
from ilpo.config import CollapseConfig, LatentConfig, RunConfig
from ilpo.data import Transitions, get_dataset
from ilpo.ensemble import LatentEnsemble, learn_latent_policy_ensemble
from ilpo.group import run_group
from ilpo.models import seeded_latent_model
from ilpo.pipeline import run_pipeline
from ilpo.sinks import NullSink
from ilpo.train import learn_latent_policy

ENV, LATENTS = "MountainCar-v0", 3


def load() -> str:
    return " ".join(f"{x:.1f}" for x in os.getloadavg())


def head(data: Transitions, n: int) -> Transitions:
    return Transitions(data.states[:n], data.next_states[:n], data.episodes[:n])


def latent_throughput(seeds: list[int], steps: int) -> tuple[float, float]:
    """(ensemble, one-by-one) seed-steps per second of latent learning, same batches."""
    config = RunConfig(env=ENV, method="ilpo", latents=LATENTS)
    dataset, _, _ = get_dataset(config.dataset_config())
    data = head(dataset.transitions, steps * config.latent.batch_size)  # one epoch = steps
    latent, collapse = LatentConfig(epochs=1), CollapseConfig()
    obs_dim = data.states.shape[1]

    start = time.perf_counter()
    ensemble = LatentEnsemble.from_seeds(seeds, obs_dim, LATENTS)
    learn_latent_policy_ensemble(
        ensemble, data, latent, collapse, seeds=seeds, sinks=[NullSink()] * len(seeds),
        callbacks=[Callback()] * len(seeds), log_every=config.log_every,
    )  # fmt: skip
    together = len(seeds) * steps / (time.perf_counter() - start)

    start = time.perf_counter()
    for seed in seeds:
        model = seeded_latent_model(seed, obs_dim, LATENTS)
        learn_latent_policy(
            model, data, latent, collapse, seed=seed, sink=NullSink(), callback=Callback(),
            log_every=config.log_every,
        )  # fmt: skip
    alone = len(seeds) * steps / (time.perf_counter() - start)
    return together, alone


def end_to_end(seeds: list[int]) -> tuple[float, float, float, float]:
    """Wall seconds of run_group and of run_pipeline per seed at tiny budgets, and the
    latent-phase seconds of each."""
    config = RunConfig(
        env=ENV, method="ilpo", latents=LATENTS, dataset_size=6400,
        latent={"epochs": 2}, remap={"steps": 100, "eval_every": 50, "final_episodes": 1},
        log_every=20,
    )  # fmt: skip
    get_dataset(config.dataset_config())  # recorded once, outside the timings
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        start = time.perf_counter()
        summaries = run_group(config, seeds, [out / f"group{s}" for s in seeds])
        group = time.perf_counter() - start
        assert all(s.status == "succeeded" for s in summaries)
        group_latent = (summaries[0].timings or {})["latent"]
        start, single_latent = time.perf_counter(), 0.0
        for seed in seeds:
            run = config.model_copy(update={"seed": seed})
            summary = run_pipeline(run, out / f"single{seed}")
            single_latent += (summary.timings or {})["latent"]
        single = time.perf_counter() - start
    return group, single, group_latent, single_latent


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--seeds", type=int, default=12)
    parser.add_argument("--steps", type=int, default=600, help="latent steps per seed")
    parser.add_argument("--skip-e2e", action="store_true")
    args = parser.parse_args()
    torch.set_num_threads(1)
    seeds = list(range(args.seeds))
    print(f"torch {torch.__version__}, 1 thread, {len(seeds)} seeds; load average {load()}")

    together, alone = latent_throughput(seeds, args.steps)
    print(
        f"latent learning ({ENV}, ILPO, |Z|={LATENTS}, batch 32, {args.steps} steps/seed): "
        f"ensemble {together:.0f} seed-steps/s, one by one {alone:.0f} seed-steps/s, "
        f"ratio {together / alone:.2f}x (target >= 2.5x); load average {load()}"
    )
    if args.skip_e2e:
        return
    group, single, group_latent, single_latent = end_to_end(seeds)
    print(
        f"end to end at tiny budgets: run_group {group:.1f} s, run_pipeline x {len(seeds)} "
        f"{single:.1f} s, ratio {single / group:.2f}x (latent phase {group_latent:.1f} s vs "
        f"{single_latent:.1f} s: {single_latent / group_latent:.2f}x); load average {load()}"
    )


if __name__ == "__main__":
    main()

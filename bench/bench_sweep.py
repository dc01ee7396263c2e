"""Training the seeds of one group together (ilpo.training.ensemble, ilpo.running.group) vs one by
one.

For one 12-seed group (MountainCar-v0, ILPO, |Z| = 3, the deterministic expert's data) it
measures in the same run, on one core (torch threads 1, one process):

1. latent learning: the ensemble's throughput in seed-steps/s (``--steps`` steps of batch 32
   for each seed) against the same seeds trained one by one with ``learn_latent_policy``;
   target >= 2.5x;
2. end to end at tiny budgets: ``run_group`` against ``run_pipeline`` once per seed
   (``--remaps`` remappings per member, 1 by default); target >= 3x.

The machine may be shared: the load average is printed with the figures, and rates per CPU
second of this process beside those per wall second. torch.compile of the ensemble's forward
and losses was measured too (torch 2.13 CPU, loaded machine): 160 s to compile and ~15% slower
per step than eager, so it is not used.

Measured with the defaults, the code before and after the hand-written ensemble backward and
``ilpo.training.memory.retain_freed_memory`` run side by side on the same shared 2-core machine (two
nice-0 experiments beside them, load average 5-12; per CPU second, the steadier figure):
latent learning 2.78x -> 3.02x (ensemble 521-634 -> 542-716 seed-steps per CPU s, one by one
184-233 in both), end to end 2.89x -> 3.15x (run_group 8.5 -> 7.8 CPU s, one by one 24.5 CPU s).
The ensemble step is now mostly memory traffic: its fused Adam streams 2.4 M stacked
parameters and moments (~67 MB) every step, and the stacked weights no longer fit the cache.

On a quiet machine (load 0.6-0.9, the other core idle), defaults: latent learning 2.54x and
2.81x (ensemble 1,180-1,316 seed-steps/s, one by one 465-469), end to end 3.05x (run_group
4.5 s, one by one 13.7 s).

On another machine (AMD EPYC with AVX2 only, effective cache below 10 MB; 2026-12-22, idle,
defaults) the targets were missed: latent learning 2.00x and 2.05x (ensemble 535-643
seed-steps/s, one by one 261-321), end to end 2.74x and 2.92x (run_group 9.5-10.5 CPU s, one by
one 25.9-30.5). There MKL's batched products run at ~24 GFLOPS on the (12, 32, 256) x
(12, 256, 256) shape (half of the ensemble step is batched products, a ninth fused Adam).
Then the ensemble's forward and backward went through ``ilpo.native``'s latent.c (seed by seed
in the cache, 70-87 GFLOPS on these shapes): forward and backward of 12 MountainCar models
15.2 -> 10.6 ms, the whole step ~19 -> ~15 ms; and the remapping's ARN updates through
update.c. Same machine, same day, three runs of the defaults (the last two ``--rounds 3``):
latent learning median 2.49x, 2.78x and 2.33x (ensemble 546-842 seed-steps/s, one by one
199-326), end to end 2.95x, 3.44x and 3.38x (run_group 7.5-8.9 s, one by one 25.6-26.3 s).
The neighbours' noise there moves a ratio by 20% from run to run.
Then each seed's whole step (forward, the losses of Eqs. 5, 6, 9, 10, backward) went into one
pass of latent.c, so that a seed's activations stay in the cache from its forward to its
backward and autograd is out of the loop: the ensemble step ~16 -> ~13 ms. Same machine,
2026-12-22, idle, ``--rounds 3``: latent learning median 3.02x and 2.93x (rounds 2.86x to
3.31x; ensemble 758-915 seed-steps/s, one by one 251-312), end to end 4.10x (run_group 6.4 s,
one by one 26.2 s).

    .venv/bin/python bench/bench_sweep.py [--seeds 12] [--steps 600] [--rounds 2] [--skip-e2e]
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path

import torch

from ilpo.config import CollapseConfig, LatentConfig, RunConfig
from ilpo.data.datasets import Transitions, get_dataset
from ilpo.networks.vector import seeded_latent_model
from ilpo.running.group import run_group
from ilpo.running.pipeline import run_pipeline
from ilpo.training.callbacks import Callback
from ilpo.training.ensemble import LatentEnsemble, learn_latent_policy_ensemble
from ilpo.training.single import learn_latent_policy
from ilpo.training.sinks import NullSink

ENV, LATENTS = "MountainCar-v0", 3


def load() -> str:
    return " ".join(f"{x:.1f}" for x in os.getloadavg())


def head(data: Transitions, n: int) -> Transitions:
    return Transitions(data.states[:n], data.next_states[:n], data.episodes[:n])


class Clock:
    """Wall and CPU seconds of this process: on a shared machine CPU time is the steadier."""

    def __init__(self) -> None:
        self.wall, self.cpu = time.perf_counter(), time.process_time()

    def seconds(self) -> tuple[float, float]:
        return time.perf_counter() - self.wall, time.process_time() - self.cpu

    def rates(self, work: float) -> tuple[float, float]:
        wall, cpu = self.seconds()
        return work / wall, work / cpu


def latent_throughput(seeds: list[int], steps: int, rounds: int) -> list[tuple[float, ...]]:
    """Seed-steps per second of latent learning on the same batches, per round:
    (ensemble per wall s, one by one per wall s, ensemble per CPU s, one by one per CPU s).
    Rounds alternate which goes first, so a change of the machine's load hits both."""
    config = RunConfig(env=ENV, method="ilpo", latents=LATENTS)
    dataset, _, _ = get_dataset(config.dataset_config())
    data = head(dataset.transitions, steps * config.latent.batch_size)  # one epoch = steps
    latent, collapse = LatentConfig(epochs=1), CollapseConfig()
    obs_dim, work = data.states.shape[1], len(seeds) * steps

    def together() -> tuple[float, float]:
        clock = Clock()
        ensemble = LatentEnsemble.from_seeds(seeds, obs_dim, LATENTS)
        learn_latent_policy_ensemble(
            ensemble, data, latent, collapse, seeds=seeds, sinks=[NullSink()] * len(seeds),
            callbacks=[Callback()] * len(seeds), log_every=config.log_every,
        )  # fmt: skip
        return clock.rates(work)

    def alone() -> tuple[float, float]:
        clock = Clock()
        for seed in seeds:
            model = seeded_latent_model(seed, obs_dim, LATENTS)
            learn_latent_policy(
                model, data, latent, collapse, seed=seed, sink=NullSink(), callback=Callback(),
                log_every=config.log_every,
            )  # fmt: skip
        return clock.rates(work)

    # Warm-up: the first optimizer step of a process imports torch._dynamo (seconds).
    learn_latent_policy(
        seeded_latent_model(0, obs_dim, LATENTS), head(data, 64), latent, collapse, seed=0,
        sink=NullSink(), callback=Callback(), log_every=config.log_every,
    )  # fmt: skip
    out = []
    for r in range(rounds):
        if r % 2 == 0:
            a, b = together(), alone()
        else:
            b, a = alone(), together()
        out.append((a[0], b[0], a[1], b[1]))
    return out


def end_to_end(seeds: list[int], remaps: int) -> tuple[tuple[float, float], ...]:
    """run_group against run_pipeline per seed at tiny budgets (``remaps`` remappings per
    member): ((group wall s, CPU s), (one by one wall s, CPU s), (latent phase s of each))."""
    config = RunConfig(
        env=ENV, method="ilpo", latents=LATENTS, dataset_size=6400, latent={"epochs": 2},
        remap={"steps": 100, "eval_every": 50, "final_episodes": 1, "repeats": remaps},
        log_every=20,
    )  # fmt: skip
    get_dataset(config.dataset_config())  # recorded once, outside the timings
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        clock = Clock()
        summaries = run_group(config, seeds, [out / f"group{s}" for s in seeds])
        group = clock.seconds()
        assert all(s.status == "succeeded" for s in summaries)
        group_latent = (summaries[0].timings or {})["latent"]
        clock, single_latent = Clock(), 0.0
        for seed in seeds:
            run = config.model_copy(update={"seed": seed})
            summary = run_pipeline(run, out / f"single{seed}")
            single_latent += (summary.timings or {})["latent"]
        single = clock.seconds()
    return group, single, (group_latent, single_latent)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--seeds", type=int, default=12)
    parser.add_argument("--steps", type=int, default=600, help="latent steps per seed")
    parser.add_argument("--rounds", type=int, default=2, help="alternating measurements")
    parser.add_argument("--skip-e2e", action="store_true")
    parser.add_argument("--remaps", type=int, default=1, help="remappings per member (e2e)")
    args = parser.parse_args()
    torch.set_num_threads(1)
    seeds = list(range(args.seeds))
    print(f"torch {torch.__version__}, 1 thread, {len(seeds)} seeds; load average {load()}")

    rounds = latent_throughput(seeds, args.steps, args.rounds)
    print(f"latent learning ({ENV}, ILPO, |Z|={LATENTS}, batch 32, {args.steps} steps/seed):")
    for a_wall, b_wall, a_cpu, b_cpu in rounds:
        print(
            f"  ensemble {a_wall:.0f} seed-steps/s, one by one {b_wall:.0f}: ratio "
            f"{a_wall / b_wall:.2f}x per wall second; per CPU second {a_cpu:.0f} vs {b_cpu:.0f}: "
            f"{a_cpu / b_cpu:.2f}x"
        )
    wall = statistics.median(a / b for a, b, _, _ in rounds)
    cpu = statistics.median(a / b for _, _, a, b in rounds)
    print(f"  median ratio {wall:.2f}x wall, {cpu:.2f}x CPU (target >= 2.5x); load {load()}")
    if args.skip_e2e:
        return
    (group, group_cpu), (single, single_cpu), (g_lat, s_lat) = end_to_end(seeds, args.remaps)
    print(
        f"end to end at tiny budgets ({args.remaps} remap(s) per member): run_group {group:.1f} s "
        f"({group_cpu:.1f} CPU s), run_pipeline x {len(seeds)} {single:.1f} s ({single_cpu:.1f} "
        f"CPU s): ratio {single / group:.2f}x wall, {single_cpu / group_cpu:.2f}x CPU (target "
        f">= 3x); latent phase {g_lat:.1f} s vs {s_lat:.1f} s: {s_lat / g_lat:.2f}x wall; "
        f"load average {load()}"
    )


if __name__ == "__main__":
    main()

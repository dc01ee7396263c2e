"""Remapping throughput for a group of latent policies: batched engine vs. run by run.

The paper's protocol remaps each of 12 latent policies 25 times. This bench does the same
remapping runs both ways on fresh latent models (remapping costs do not depend on training):

- batched: ``remap_batched`` + ``final_evaluation_batched`` for all 12 x 25 runs at once;
- one by one: ``remap_actions`` + ``final_evaluation`` per run, as the pipeline does, timed on
  ``--baseline-runs`` runs (its cost is linear in the number of runs), half before and half
  after the batched ones as the machine's load drifts, and checked to give the same return
  curves and final returns as the batched engine for those runs.

Environment steps count the budget plus every greedy episode's steps (episode length = |return|
on CartPole and MountainCar, where each step is worth +-1). The default budget is the paper's
scaled down by 5 (200 steps, a greedy episode every 50, 2 final episodes instead of 10), so the
share of greedy-episode steps is the paper's. Target: batched >= 10x the one-by-one rate.
Rates per CPU second of this process are printed beside those per wall second: on the shared
machine the wall rates swing with the other processes' load.

Measured (MountainCar-v0, defaults, 2-core machine shared with two nice-0 experiments, load
average 8-15; CPU ratios): before the hand-written ARN backward and ``retain_freed_memory``
7.8x (batched 12,232 env-steps per CPU s, one by one 1,560; 8.9x wall); after, 9.1x (13,190
vs 1,454; 9.7x wall). The batched step is now memory bound: its fused Adam streams 300 ARNs'
~20 M parameters and moments (~570 MB) every step (a quarter of its time; the matrix
products most of the rest).

On a quiet machine (load 0.7-0.8) the one-by-one baseline is twice as fast (2,958 env-steps
per s) and the ratio lower: 7.6x (batched 22,626). Then the greedy episodes went a cache-sized
chunk of ARNs at a time (``GREEDY_CHUNK_BYTES``): the batched engine's CPU time on these
defaults went from 25.3 and 26.5 s to 24.1 and 24.4 s (A/B in one process, alternating, the
machine loaded by two experiments; the same return curves and final returns), about 0.93x.
Chunking the ARN updates the same way gave nothing (118 to 126 ms a step for 1 to 12 chunks):
that step is bound by the batched products' arithmetic and Adam's streaming.

Then the greedy actions (greedy episodes and the acting step: one or two rows per ARN) went
through ``ilpo.native``'s compiled loop, which reads each weight matrix once without packing it.
Another machine (AMD EPYC with AVX2, effective cache below 10 MB, noisy neighbours): the batched
engine's CPU time on these defaults, six A/B pairs in one process, alternating, identical
results: median 32.6 s (torch) -> 30.4 s (compiled), 7% less; greedy episodes of 300 ARNs
alone 1.87 -> 1.41 s. Ratio there: 8.4x before (batched 16,273 vs 1,929 env-steps per CPU s).
Still short of 10x: more than half of the batched time (55% here, 64% at the paper's budget)
is the ARN update: batched products at MKL's ~55 GFLOPS for these shapes (88 for a large
square product) and Adam streaming ~580 MB a step at ~37 GB/s. torch.compile's C++ GEMM
templates (max-autotune) were 3x faster on the |Z|-row products but slower on the whole step.

Then each ARN's loss and gradient went through ``ilpo.native``'s update.c: network by network
in the cache, one register-blocked kernel for every product (75-90 GFLOPS on these shapes where
torch's batched products and the passes between them averaged ~30). The update of 300
MountainCar ARNs: 84-110 ms (torch) -> 52 ms, plus Adam's ~19 ms either way. Same machine,
2026-12-22, idle but for noisy neighbours, four runs of the defaults: 10.3x, 12.2x, 10.4x and
15.5x (batched 14,612-18,291 env-steps per CPU s, one by one 940-1,771: the neighbours slow the
one-by-one side most); CartPole 6.2x, 7.2x and 7.3x (short greedy episodes: the update is
most of both sides); the paper's budget (``--steps 1000 --final-episodes 10``) 14.5x (batched
136 s for 300 runs, 174 s before). Same machine, 2026-12-22, defaults: MountainCar 14.5x
(batched 16,594 env-steps/s, one by one 1,148), CartPole 8.4x.

    .venv/bin/python bench/bench_remap.py [--env MountainCar-v0 CartPole-v1] [--steps 200]
"""

from __future__ import annotations

import argparse
import os
import time

import torch

from ilpo import native
from ilpo.config import RemapConfig
from ilpo.environments.registry import env_info
from ilpo.networks.vector import LatentModel
from ilpo.remapping.batched import final_evaluation_batched, remap_batched
from ilpo.remapping.single import RemapResult, final_evaluation, remap_actions
from ilpo.running.pipeline import REPEAT_SEED_STRIDE
from ilpo.training.callbacks import Callback
from ilpo.training.sinks import NullSink

BENCH_ENVS = ("MountainCar-v0", "CartPole-v1")  # rewards of +-1 per step: length = |return|


def load() -> str:
    return " ".join(f"{x:.1f}" for x in os.getloadavg())


def seconds() -> tuple[float, float]:
    """(wall, CPU) seconds of this process: on a shared machine CPU time is the steadier."""
    return time.perf_counter(), time.process_time()


def since(start: tuple[float, float]) -> tuple[float, float]:
    now = seconds()
    return now[0] - start[0], now[1] - start[1]


def env_steps(config: RemapConfig, result: RemapResult, finals: list[float]) -> int:
    greedy = [ret for _, ret in result.return_curve] + finals
    return config.steps + int(sum(abs(ret) for ret in greedy))


def one_by_one(
    models: list[LatentModel],
    env_id: str,
    config: RemapConfig,
    seeds: list[list[int]],
    subset: list[tuple[int, int]],
) -> tuple[float, dict[tuple[int, int], tuple[RemapResult, list[float]]]]:
    """The pipeline's way: remap_actions then final_evaluation, run after run;
    ((wall, CPU) seconds, runs)."""
    start, done = seconds(), {}
    for m, r in subset:
        result = remap_actions(
            models[m], env_id, config, seed=seeds[m][r], sink=NullSink(), callback=Callback(),
            log_every=20,
        )  # fmt: skip
        returns = final_evaluation(
            models[m], result.arn, env_id, config.final_episodes, seed=seeds[m][r],
            callback=Callback(),
        )  # fmt: skip
        done[(m, r)] = (result, returns)
    return since(start), done


def bench_env(env_id: str, args: argparse.Namespace) -> None:
    info = env_info(env_id)
    config = RemapConfig(
        steps=args.steps, eval_every=args.eval_every, final_episodes=args.final_episodes
    )
    models = []
    for m in range(args.models):
        torch.manual_seed(m)
        models.append(LatentModel(info.obs_shape[0], max(2, info.n_actions)))
    seeds = [[m + REPEAT_SEED_STRIDE * r for r in range(args.remaps)] for m in range(args.models)]
    runs = args.models * args.remaps

    subset = [(n % args.models, n // args.models) for n in range(min(args.baseline_runs, runs))]
    half = len(subset) // 2  # half the baseline before, half after: the machine's load drifts
    first, single_runs = one_by_one(models, env_id, config, seeds, subset[:half])

    start = seconds()
    results = remap_batched(models, env_id, config, seeds)
    finals = final_evaluation_batched(
        models, [[r.arn for r in row] for row in results], env_id, config.final_episodes,
        seeds=seeds,
    )  # fmt: skip
    batched_s, batched_cpu = since(start)
    batched_steps = sum(
        env_steps(config, results[m][r], finals[m][r])
        for m in range(args.models)
        for r in range(args.remaps)
    )

    (more_s, more_cpu), more_runs = one_by_one(models, env_id, config, seeds, subset[half:])
    single_s, single_cpu = first[0] + more_s, first[1] + more_cpu
    single_runs.update(more_runs)
    single_steps = sum(env_steps(config, *single_runs[run]) for run in subset)
    same = sum(
        single_runs[(m, r)][0].return_curve == results[m][r].return_curve
        and single_runs[(m, r)][1] == finals[m][r]
        for m, r in subset
    )

    batched_rate, single_rate = batched_steps / batched_s, single_steps / single_s
    batched_cpu_rate, single_cpu_rate = batched_steps / batched_cpu, single_steps / single_cpu
    print(
        f"{env_id}: {args.models} models x {args.remaps} remaps, {config.steps} steps, "
        f"greedy episode every {config.eval_every}, {config.final_episodes} final episodes"
    )
    print(
        f"  batched    {batched_rate:9.0f} env-steps/s, {batched_cpu_rate:9.0f} per CPU s "
        f"({runs} runs, {batched_s:.1f} s)"
    )
    print(
        f"  one by one {single_rate:9.0f} env-steps/s, {single_cpu_rate:9.0f} per CPU s "
        f"({len(subset)} runs, {single_s:.1f} s; all {runs}: ~{single_s / len(subset) * runs:.0f}"
        " s)"
    )
    print(
        f"  ratio {batched_rate / single_rate:.1f}x per wall second, "
        f"{batched_cpu_rate / single_cpu_rate:.1f}x per CPU second (target >= 10x); same return "
        f"curves and final returns in {same} of {len(subset)} compared runs; load {load()}"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", nargs="+", choices=BENCH_ENVS, default=list(BENCH_ENVS))
    parser.add_argument("--models", type=int, default=12)
    parser.add_argument("--remaps", type=int, default=25)
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--eval-every", type=int, default=50)
    parser.add_argument("--final-episodes", type=int, default=2)
    parser.add_argument("--baseline-runs", type=int, default=6)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    compiled = (
        "compiled (ilpo.native)"
        if native.library() is not None
        else "torch (ILPO_NATIVE=0 or no cc)"
    )
    print(
        f"torch {torch.__version__}, {args.threads} thread(s); greedy passes: {compiled}; "
        f"load average {load()}"
    )
    torch.optim.Adam([torch.zeros(1, requires_grad=True)])  # the first optimizer imports a lot
    for env_id in args.env:
        bench_env(env_id, args)


if __name__ == "__main__":
    main()

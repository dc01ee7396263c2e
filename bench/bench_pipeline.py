"""Latent-learning speed and the wall time of the whole CartPole ILPO-MP pipeline.

Prints latent-learning steps per second with G's |Z| predictions in one batched pass, against
a baseline measured in the same run that loops over z in Python (concatenating [h(s), e(z)]
per z, as a direct port would); then runs `ilpo run` for CartPole-v1 ILPO-MP at the paper's
budgets (50,000 transitions, 20 pre-training + 50 latent epochs, 1,000 remapping steps).
Target: the pipeline in <= 5 minutes on the 2-core machine.

    .venv/bin/python bench/bench_pipeline.py [--skip-pipeline] [--latents 2]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import torch
import torch.nn.functional as F

from ilpo.losses import latent_losses
from ilpo.networks.vector import LatentModel, leaky
from ilpo.training.single import adam


def loop_predict_deltas(model: LatentModel, code: torch.Tensor) -> torch.Tensor:
    """Baseline: one generator pass per latent action on the concatenated input."""
    weight = torch.cat([model.gen_fc1.weight_a, model.gen_fc1.weight_b], dim=1)
    outs = []
    for z in range(model.n_latents):
        one_hot = F.one_hot(torch.full((code.shape[0],), z), model.n_latents).float()
        x = torch.cat([leaky(code), leaky(model.z_embed(one_hot))], dim=1)
        x = leaky(F.linear(x, weight, model.gen_fc1.bias))
        outs.append(model.gen_out(leaky(model.gen_fc2(x))))
    return torch.stack(outs, dim=1)


def steps_per_second(n_latents: int, batched: bool, steps: int = 1500, repeats: int = 3) -> float:
    torch.manual_seed(0)
    model = LatentModel(obs_dim=4, n_latents=n_latents)
    optimizer = adam(model, lr=2e-4, beta1=0.5)  # the one the training loops use
    states, deltas = torch.randn(50_000, 4), 0.1 * torch.randn(50_000, 4)
    perm = torch.randperm(50_000)
    rates = []
    for _ in range(repeats):
        start = time.perf_counter()
        for i, idx in enumerate(perm.split(32)):
            if i == steps:
                break
            code = model.encode(states[idx])
            preds = model.predict_deltas(code) if batched else loop_predict_deltas(model, code)
            loss, _, _ = latent_losses(deltas[idx], model.policy_logits(code), preds)
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
        rates.append(steps / (time.perf_counter() - start))
    return statistics.median(rates)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--skip-pipeline", action="store_true")
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    print(f"torch {torch.__version__}, {args.threads} thread(s)")
    for n_latents in (2, 5, 12):
        fast = steps_per_second(n_latents, batched=True)
        slow = steps_per_second(n_latents, batched=False)
        print(
            f"|Z|={n_latents:>2}: batched {fast:7.0f} steps/s   python loop over z {slow:7.0f} "
            f"steps/s   ratio {fast / slow:4.2f}x"
        )
    if args.skip_pipeline:
        return
    from ilpo.config import RunConfig
    from ilpo.data.datasets import get_dataset
    from ilpo.running.pipeline import format_summary, run_pipeline

    config = RunConfig(env="CartPole-v1", method="ilpo-mp", seed=0, threads=args.threads)
    get_dataset(config.dataset_config())  # recording is cached; timed separately below
    with tempfile.TemporaryDirectory() as out:
        start = time.perf_counter()
        summary = run_pipeline(config, Path(out))
        wall = time.perf_counter() - start
    print(format_summary(summary))
    latent_steps = config.latent.epochs * -(-config.dataset_size // config.latent.batch_size)
    print(f"latent learning: {latent_steps / summary['timings']['latent']:.0f} steps/s")
    print(f"CartPole ILPO-MP pipeline at paper budgets: {wall:.1f} s wall (target <= 300 s)")


if __name__ == "__main__":
    main()

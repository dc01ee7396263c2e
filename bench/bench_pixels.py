"""Latent-learning speed of pixel Pong (64x64x2 frames, batch 32, |Z| = 6) vs. vector Pong.

One latent-learning step is what ``ilpo.training.single.learn_latent_policy`` does per batch:
forward
for all z, Eqs. 5 + 6, backward, Adam. The pixel steps take their batches from
``ilpo.networks.pixel.PixelBatches`` (uint8 frames of rendered random Pong states, scaled per
batch);
the baseline, measured in the same run on the same device, is the vector Pong model
(6-value states). Prints steps/s of each, the ratio, and what 50 epochs of 50,000
transitions (78,150 steps, paper A.1) would take.

    .venv/bin/python bench/bench_pixels.py [--device cuda] [--steps 30] [--threads 1]
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable

import numpy as np
import torch

from ilpo.data.pixels import render_frames
from ilpo.losses import latent_losses
from ilpo.networks.pixel import PixelBatches, PixelLatentModel
from ilpo.networks.vector import LatentModel

N = 2048  # transitions held (rendered once); the batches are drawn from them
EPOCH_STEPS = 50 * 1563  # 50 latent epochs of 50,000 transitions in batches of 32


def pong_frames(n: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Random Pong vector states, their next states one small move later, and 2-stacks."""
    rng = np.random.default_rng(seed)
    states = rng.uniform(-0.8, 0.8, (n, 6)).astype(np.float32)
    nxt = np.clip(states + rng.normal(0, 0.04, states.shape), -1, 1).astype(np.float32)
    f_s, f_n = render_frames("ilpo/Pong-v0", states), render_frames("ilpo/Pong-v0", nxt)
    return states, nxt, np.concatenate([f_s, f_n], axis=-1)


def timed_steps(
    model: torch.nn.Module,
    batch: Callable[[torch.Tensor], tuple[torch.Tensor, torch.Tensor]],
    steps: int,
    device: torch.device,
    repeats: int,
) -> float:
    optimizer = torch.optim.Adam(model.parameters(), lr=2e-4, betas=(0.5, 0.999))
    generator = torch.Generator().manual_seed(0)

    def step() -> None:
        idx = torch.randint(0, N, (32,), generator=generator)
        s, delta = batch(idx)
        logits, predictions = model(s)
        loss, _, _ = latent_losses(delta, logits, predictions)  # Eqs. 5 + 6
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()

    for _ in range(3):  # warm-up (allocator, kernels)
        step()
    rates = []
    for _ in range(repeats):
        if device.type == "cuda":
            torch.cuda.synchronize()
        start = time.perf_counter()
        for _ in range(steps):
            step()
        if device.type == "cuda":
            torch.cuda.synchronize()
        rates.append(steps / (time.perf_counter() - start))
    return statistics.median(rates)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--steps", type=int, default=30, help="pixel steps per repeat")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--latents", type=int, default=6)
    parser.add_argument("--threads", type=int, default=1, help="torch intra-op threads (CPU)")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    device = torch.device(args.device)
    torch.manual_seed(0)

    states, nxt, frames = pong_frames(N + 1, seed=0)
    # Stacks as at an episode start: (s, s) -> (s, s'), oldest frame first.
    pix_s = np.ascontiguousarray(frames[:N, :, :, [0, 0]])
    pix_n = np.ascontiguousarray(frames[:N, :, :, [0, 1]])
    pixels = PixelBatches(pix_s, pix_n, device)
    vec_s = torch.as_tensor(states[:N], device=device)
    vec_d = torch.as_tensor(nxt[:N] - states[:N], device=device)

    pixel_model = PixelLatentModel((64, 64, 2), args.latents).to(device)
    vector_model = LatentModel(6, args.latents).to(device)
    pixel_rate = timed_steps(pixel_model, pixels.batch, args.steps, device, args.repeats)
    vector_rate = timed_steps(
        vector_model,
        lambda idx: (vec_s[idx.to(device)], vec_d[idx.to(device)]),
        args.steps * 20,
        device,
        args.repeats,
    )
    params = sum(p.numel() for p in pixel_model.parameters())
    print(f"device {device}, {torch.get_num_threads()} thread(s), batch 32, |Z| = {args.latents}")
    print(f"pixel Pong 64x64x2 ({params:,} parameters): {pixel_rate:8.1f} latent steps/s")
    print(f"vector Pong (baseline):                      {vector_rate:8.1f} latent steps/s")
    print(
        f"pixel / vector: {pixel_rate / vector_rate:.4f} ({vector_rate / pixel_rate:.0f}x slower)"
    )
    hours, minutes = EPOCH_STEPS / pixel_rate / 3600, EPOCH_STEPS / vector_rate / 60
    print(
        f"50 latent epochs of 50,000 transitions ({EPOCH_STEPS:,} steps): "
        f"pixel {hours:.1f} h, vector {minutes:.1f} min"
    )


if __name__ == "__main__":
    main()

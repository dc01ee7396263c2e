"""A tiny VQ latent-action model whose codebook collapses, watched by ILPO Studio.

Not ILPO: the latent-action model of LAPO / LAPA / Genie in miniature. An inverse-dynamics
encoder maps (s, s') to a vector, the nearest of ``--codes`` codebook vectors quantizes it
(VQ-VAE, straight-through gradient, commitment loss), and a forward decoder predicts
s' - s from (s, code). Without code resets most codes are never picked again after the first
steps: codebook collapse. Every batch's chosen codes go to the server with
``StudioSink.latents``; the server computes the same collapse signals as for ILPO runs
(unique codes per batch, normalized perplexity, idle steps and dead codes, the collapse
verdict, alerts and webhook) and draws them on the run page (docs/diagnostics.md).

    ilpo serve &                                   # the studio, http://127.0.0.1:8000
    python examples/vq_latent_actions.py --steps 2000

The dataset is recorded from a shipped expert (``ilpo.data.datasets``), nothing is downloaded;
``--dataset`` reads a state-only dataset file instead.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np
import torch
from torch import nn

from app.client import StudioClient
from ilpo.config import DatasetConfig
from ilpo.data.datasets import Dataset, load_dataset, record_dataset


class VQLatentActions(nn.Module):
    """Inverse dynamics -> nearest code -> forward dynamics."""

    def __init__(self, obs_dim: int, codes: int, dim: int = 16, width: int = 64) -> None:
        super().__init__()
        self.encoder = nn.Sequential(
            nn.Linear(2 * obs_dim, width), nn.ReLU(), nn.Linear(width, dim)
        )  # fmt: skip
        self.codebook = nn.Embedding(codes, dim)
        self.decoder = nn.Sequential(
            nn.Linear(obs_dim + dim, width), nn.ReLU(), nn.Linear(width, obs_dim)
        )  # fmt: skip

    def forward(
        self, s: torch.Tensor, s_next: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(predicted delta, chosen codes, VQ loss)."""
        e = self.encoder(torch.cat([s, s_next], dim=1))
        codes = torch.cdist(e, self.codebook.weight).argmin(dim=1)
        q = self.codebook(codes)
        # VQ-VAE: codebook term + 0.25 * commitment; straight-through to the encoder
        vq_loss = (q - e.detach()).pow(2).mean() + 0.25 * (e - q.detach()).pow(2).mean()
        q_st = e + (q - e).detach()
        return self.decoder(torch.cat([s, q_st], dim=1)), codes, vq_loss


def load(args: argparse.Namespace) -> Dataset:
    if args.dataset:
        return load_dataset(Path(args.dataset))
    return record_dataset(DatasetConfig(env=args.env, size=args.size, seed=args.seed))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--url", default="http://127.0.0.1:8000", help="the studio's URL")
    parser.add_argument("--token", default=None, help="API token (default: ILPO_STUDIO_TOKEN)")
    parser.add_argument("--env", default="MountainCar-v0", help="expert to record from")
    parser.add_argument("--size", type=int, default=2000, help="transitions to record")
    parser.add_argument("--dataset", default=None, help="a dataset file instead of recording")
    parser.add_argument("--codes", type=int, default=8, help="codebook size |Z|")
    parser.add_argument("--steps", type=int, default=1500, help="training batches")
    parser.add_argument("--batch-size", type=int, default=64)
    parser.add_argument("--lr", type=float, default=1e-3)
    parser.add_argument("--log-every", type=int, default=10, help="batches per signal window")
    parser.add_argument("--window", type=int, default=200, help="collapse window (batches)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--name", default="vq-latent-actions")
    args = parser.parse_args(argv)

    torch.manual_seed(args.seed)
    data = load(args)
    states = torch.as_tensor(np.asarray(data.transitions.states), dtype=torch.float32)
    nexts = torch.as_tensor(np.asarray(data.transitions.next_states), dtype=torch.float32)
    states, nexts = states.reshape(len(states), -1), nexts.reshape(len(nexts), -1)
    # normalized states: the decoder's loss weighs every dimension alike
    mean, std = states.mean(dim=0), states.std(dim=0).clamp_min(1e-6)
    states, nexts = (states - mean) / std, (nexts - mean) / std
    model = VQLatentActions(states.shape[1], args.codes)
    optimizer = torch.optim.Adam(model.parameters(), lr=args.lr)
    generator = torch.Generator().manual_seed(args.seed)

    client = StudioClient(args.url, token=args.token)
    config = {
        "model": "vq-latent-actions",
        "codes": args.codes,
        "steps": args.steps,
        "dataset_size": len(states),
        "log_every": args.log_every,
        "collapse": {"window": args.window, "warmup": 0},
    }
    run = client.create_external_run(
        args.name, config=config, env=data.metadata.env_id, method="vq"
    )
    sink = run.sink
    print(f"run #{run.id}: {args.url}/#/runs/{run.id}")
    usage = torch.zeros(args.codes, dtype=torch.int64)
    for step in range(1, args.steps + 1):
        idx = torch.randint(len(states), (args.batch_size,), generator=generator)
        s, s_next = states[idx], nexts[idx]
        pred, codes, vq_loss = model(s, s_next)
        recon = (pred - (s_next - s)).pow(2).mean()
        loss = recon + vq_loss
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        sink.latents(step, args.codes, choices=codes)  # the server computes the signals
        usage += torch.bincount(codes, minlength=args.codes)
        if step % args.log_every == 0:
            sink.write(step, {"vq/loss_recon": recon.item(), "vq/loss_vq": vq_loss.item()})
            sink.progress("latent", step, args.steps)
    p = usage.double() / usage.sum()
    perplexity = math.exp(float(-(p[p > 0] * p[p > 0].log()).sum())) / args.codes
    summary = {
        "latents": args.codes,
        "codes_used": int((usage > 0).sum()),
        "perplexity": perplexity,
    }
    run.finish("succeeded", summary)
    client.close()
    print(f"codes used: {summary['codes_used']} of {args.codes}, perplexity {perplexity:.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Collapse signals beyond the unique latents per batch, as pure tensor functions.

Every function takes tensors whose last axes are the batch and/or the latent axis |Z| and
accepts any leading axes (the seed axis of ``ilpo.training.ensemble``), so the single-run loop and
the
batched ensemble compute the same numbers with the same code. ``LatentWindow`` accumulates a
logging window of per-batch values (a few cheap ops per step on tensors the loop already has)
and turns them into the window's signals at flush time.

Signals (docs/diagnostics.md):
- normalized perplexity of latent usage, exp(H) / |Z|: 1 uniform, 1/|Z| collapsed;
- steps since each latent was last chosen, and the dead latents (idle for ``dead_after``);
- the policy's choices and the min-winners of Eq. 5 as two distributions, their agreement
  rate and their total-variation gap;
- a mutual-information proxy I(s; z) = H(mean_s pi(.|s)) - mean_s H(pi(.|s));
- generator mode separation: mean pairwise distance of the |Z| predicted deltas / mean |delta|.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import torch


def entropy(p: torch.Tensor) -> torch.Tensor:
    """Entropy (nats) over the last axis of probabilities (0 log 0 = 0), float64."""
    p = p.double()
    return -torch.special.xlogy(p, p).sum(dim=-1)


def normalized_perplexity(counts: torch.Tensor) -> torch.Tensor:
    """exp(H(usage)) / |Z| of (..., |Z|) counts: 1 when uniform, 1/|Z| when one latent is used."""
    p = counts.double() / counts.sum(dim=-1, keepdim=True).clamp_min(1)
    return entropy(p).exp() / counts.shape[-1]


def last_chosen(previous: torch.Tensor, counts: torch.Tensor, step: int) -> torch.Tensor:
    """The step each latent was last chosen: ``step`` where ``counts`` > 0, else unchanged."""
    return torch.where(counts > 0, step, previous)


def idle_steps(last: torch.Tensor, step: int) -> torch.Tensor:
    """Steps since each latent was last chosen (``last`` = 0: never since the phase began)."""
    return step - last


def dead_latents(idle: torch.Tensor, dead_after: int) -> torch.Tensor:
    """Latents not chosen for at least ``dead_after`` steps, (..., |Z|) -> (...)."""
    return (idle >= dead_after).sum(dim=-1)


def joint_histogram(choices: torch.Tensor, winners: torch.Tensor, n_latents: int) -> torch.Tensor:
    """(..., B) policy choices and Eq. 5 min-winners -> (..., |Z|, |Z|) counts [choice, winner]."""
    k = n_latents * n_latents
    lead = choices.shape[:-1]
    rows = math.prod(lead)
    # one bincount over (row, pair) ids: O(|Z|^2) memory whatever the batch
    pairs = (choices * n_latents + winners).reshape(rows, -1)
    ids = pairs + torch.arange(rows, device=pairs.device)[:, None] * k
    flat = torch.bincount(ids.flatten(), minlength=rows * k)
    return flat.reshape(*lead, n_latents, n_latents)


def agreement_rate(joint: torch.Tensor) -> torch.Tensor:
    """Fraction of samples whose policy choice is the min-winner of Eq. 5, (..., Z, Z) -> (...)."""
    total = joint.sum(dim=(-2, -1)).double().clamp_min(1)
    return joint.diagonal(dim1=-2, dim2=-1).sum(dim=-1).double() / total


def choice_winner_gap(joint: torch.Tensor) -> torch.Tensor:
    """Total-variation distance between the choice and the min-winner distributions (0..1)."""
    return distribution_gap(joint.sum(dim=-1), joint.sum(dim=-2))


def distribution_gap(counts_a: torch.Tensor, counts_b: torch.Tensor) -> torch.Tensor:
    """Total-variation distance between two (..., |Z|) count vectors' distributions."""
    p = counts_a.double() / counts_a.sum(dim=-1, keepdim=True).clamp_min(1)
    q = counts_b.double() / counts_b.sum(dim=-1, keepdim=True).clamp_min(1)
    return 0.5 * (p - q).abs().sum(dim=-1)


def mutual_information(mean_probs: torch.Tensor, mean_entropy: torch.Tensor) -> torch.Tensor:
    """H(mean policy) - mean per-sample entropy (nats): high when pi is confident and diverse,
    0 when it is collapsed (one z everywhere) or uninformative (the same spread everywhere)."""
    return entropy(mean_probs) - mean_entropy.double()


def batch_mutual_information(probs: torch.Tensor) -> torch.Tensor:
    """``mutual_information`` of a batch of policies, (..., B, |Z|) -> (...)."""
    return mutual_information(probs.double().mean(dim=-2), entropy(probs).mean(dim=-1))


def mode_separation(predictions: torch.Tensor, deltas: torch.Tensor) -> torch.Tensor:
    """Mean pairwise distance between the |Z| predicted deltas of a state, relative to the
    mean |delta| of the batch: (..., B, |Z|, D) and (..., B, D) -> (...). 0: every z predicts
    the same next state (collapse in G)."""
    pred = predictions.double()
    n_latents = pred.shape[-2]
    dist = torch.cdist(pred, pred)  # (..., B, Z, Z), zero diagonal
    pairwise = dist.sum(dim=(-2, -1)) / (n_latents * (n_latents - 1))
    scale = deltas.double().norm(dim=-1).mean(dim=-1).clamp_min(1e-12)
    return pairwise.mean(dim=-1) / scale


@dataclass
class LatentWindow:
    """One logging window of the latent phase's collapse signals, for one run or S seeds.

    ``add`` costs a few ops per step on tensors the loop already has; ``flush`` computes the
    window's signals. Shapes carry an optional leading seed axis (``shape`` = () or (S,)).
    """

    n_latents: int
    dead_after: int
    shape: tuple[int, ...] = ()
    device: torch.device | str = "cpu"
    last: torch.Tensor = field(init=False)
    joint: torch.Tensor = field(init=False)
    prob_sum: torch.Tensor = field(init=False)
    entropy_sum: torch.Tensor = field(init=False)
    samples: int = 0

    def __post_init__(self) -> None:
        z = self.n_latents
        self.last = torch.zeros(*self.shape, z, dtype=torch.int64, device=self.device)
        self.joint = torch.zeros(*self.shape, z, z, dtype=torch.int64, device=self.device)
        self.prob_sum = torch.zeros(*self.shape, z, dtype=torch.float64, device=self.device)
        self.entropy_sum = torch.zeros(self.shape, dtype=torch.float64, device=self.device)

    def add(
        self,
        step: int,
        probs: torch.Tensor,
        choices: torch.Tensor,
        winners: torch.Tensor,
        usage: torch.Tensor,
        mean_entropy: torch.Tensor,
    ) -> None:
        """One batch: (..., B, |Z|) policy probs, (..., B) choices and min-winners, (..., |Z|)
        usage and (...) mean per-sample policy entropy (the loop's ``policy_entropies``)."""
        self.last = last_chosen(self.last, usage, step)
        self.joint += joint_histogram(choices, winners, self.n_latents)
        self.prob_sum += probs.sum(dim=-2)
        batch = probs.shape[-2]
        self.entropy_sum += mean_entropy * batch
        self.samples += batch

    def flush(
        self, step: int, predictions: torch.Tensor, deltas: torch.Tensor
    ) -> dict[str, torch.Tensor]:
        """The window's signals, each of ``shape``; ``predictions``/``deltas``: the last batch."""
        n = max(self.samples, 1)
        usage = self.joint.sum(dim=-1)  # the policy's choices over the window
        idle = idle_steps(self.last, step)
        out = {
            "perplexity": normalized_perplexity(usage),
            "dead_latents": dead_latents(idle, self.dead_after).double(),
            "agreement": agreement_rate(self.joint),
            "choice_winner_gap": choice_winner_gap(self.joint),
            "mutual_information": mutual_information(self.prob_sum / n, self.entropy_sum / n),
            "mode_separation": mode_separation(predictions.detach(), deltas),
        }
        for z in range(self.n_latents):
            out[f"idle/{z}"] = idle[..., z].double()
        self.joint.zero_()
        self.prob_sum.zero_()
        self.entropy_sum.zero_()
        self.samples = 0
        return out

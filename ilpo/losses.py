"""The losses of ILPO and ILPO-MP as pure functions, with the paper's equation numbers.

Errors are as the original computes them: squared error summed over state dimensions, mean
over the batch. Each function returns tensors (to backpropagate) and a frozen dataclass of
floats (to report).

Shapes: every tensor may carry leading dimensions before the batch (an ensemble's seed axis,
``ilpo.training.ensemble``): (..., B, D) deltas, (..., B, Z, D) predictions, (..., B, Z) probs. The
batch mean is then taken per leading index, so a loss of S seeds has shape (S,).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
import torch.nn.functional as F


@dataclass(frozen=True)
class LossMetrics:
    """Floats of one step's losses; ``as_metrics`` namespaces them for a sink."""

    def values(self) -> dict[str, float]:
        return {k: float(v) for k, v in asdict(self).items() if v is not None}

    def as_metrics(self, prefix: str) -> dict[str, float]:
        return {f"{prefix}/{k}": v for k, v in self.values().items()}


@dataclass(frozen=True)
class LatentLossMetrics(LossMetrics):
    loss_min: float
    loss_exp: float
    loss_total: float
    loss_pretrain: float | None = None
    guidance_weight: float | None = None


def squared_error(delta: torch.Tensor, predictions: torch.Tensor) -> torch.Tensor:
    """||Delta_b - G(s_b, z)||^2 for every z: (B, D) and (B, Z, D) -> (B, Z)."""
    return (predictions - delta[..., None, :]).pow(2).sum(dim=-1)


def min_loss(delta: torch.Tensor, predictions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Eq. 5: L_min = mean_b min_z ||Delta_b - G(s_b, z)||^2.

    Returns the loss and the winning z of each sample: only the winner's prediction gets a
    gradient, which is what lets the modes separate (and what collapses them, Sec. 6.4).
    """
    errors = squared_error(delta, predictions)
    best, winners = errors.min(dim=-1)
    return best.mean(dim=-1), winners


def expectation_loss(
    delta: torch.Tensor, probs: torch.Tensor, predictions: torch.Tensor
) -> torch.Tensor:
    """Eq. 6: L_exp = mean_b ||Delta_b - sum_z pi(z|s_b) G(s_b, z)||^2.

    G is behind a stop-gradient, as in the original: this loss trains the policy head (and
    the shared encoder through it), never the generator.
    """
    expected = (probs[..., None] * predictions.detach()).sum(dim=-2)
    return (delta - expected).pow(2).sum(dim=-1).mean(dim=-1)


def pretrain_loss(
    delta: torch.Tensor,
    predictions: torch.Tensor,
    labels: torch.Tensor,
    probs: torch.Tensor,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Eq. 9: L_pretrain = ||Delta - G(s, z^1)||^2 + ||z^1 - pi(z|s)||^2.

    The cluster label z^1 replaces the min of Eq. 5 (it selects the mode of G that learns the
    transition) and is the one-hot target of pi. Returns the (dynamics, policy) terms.
    """
    index = labels[..., None, None].expand(*labels.shape, 1, predictions.shape[-1])
    chosen = predictions.gather(-2, index)[..., 0, :]
    dynamics = (delta - chosen).pow(2).sum(dim=-1).mean(dim=-1)
    target = F.one_hot(labels, probs.shape[-1]).to(probs.dtype)
    policy = (target - probs).pow(2).sum(dim=-1).mean(dim=-1)
    return dynamics, policy


def guidance_weight(epoch: int, n_epochs: int) -> float:
    """Eq. 10's weight 1 - e/N of the pre-training term at epoch e (0-based) of N."""
    return 1.0 - epoch / n_epochs if n_epochs > 0 else 0.0


@dataclass(frozen=True)
class LatentLossTerms:
    """The latent objective's terms as tensors, shape () for one model or (S,) per seed."""

    total: torch.Tensor
    loss_min: torch.Tensor
    loss_exp: torch.Tensor
    winners: torch.Tensor
    """The winning z of the min of Eq. 5 for every sample: (..., B)."""
    loss_pretrain: torch.Tensor | None = None
    guidance_weight: float | None = None


def latent_loss_terms(
    delta: torch.Tensor,
    logits: torch.Tensor,
    predictions: torch.Tensor,
    guidance: tuple[torch.Tensor, float] | None = None,
) -> LatentLossTerms:
    """L_min + L_exp (ILPO), plus (1 - e/N) L_pre (Eq. 10), as tensors (see ``latent_losses``)."""
    probs = logits.softmax(dim=-1)
    l_min, winners = min_loss(delta, predictions)  # Eq. 5
    l_exp = expectation_loss(delta, probs, predictions)  # Eq. 6
    if guidance is None:
        return combine_latent_terms(l_min, l_exp, winners)
    labels, weight = guidance
    pretrain = pretrain_loss(delta, predictions, labels, probs)  # Eq. 9
    return combine_latent_terms(l_min, l_exp, winners, pretrain, weight)


def combine_latent_terms(
    l_min: torch.Tensor,
    l_exp: torch.Tensor,
    winners: torch.Tensor,
    pretrain: tuple[torch.Tensor, torch.Tensor] | None = None,
    weight: float = 0.0,
) -> LatentLossTerms:
    """The objective from its terms: L_min + L_exp, plus ``weight`` x (Eq. 9's dynamics +
    policy terms) when guided (Eq. 10). Shared with the compiled step
    (``ilpo.training.ensemble``)."""
    total = l_min + l_exp
    if pretrain is None:
        return LatentLossTerms(total, l_min, l_exp, winners)
    l_pre = pretrain[0] + pretrain[1]
    return LatentLossTerms(total + weight * l_pre, l_min, l_exp, winners, l_pre, weight)  # Eq. 10


def latent_losses(
    delta: torch.Tensor,
    logits: torch.Tensor,
    predictions: torch.Tensor,
    guidance: tuple[torch.Tensor, float] | None = None,
) -> tuple[torch.Tensor, torch.Tensor, LatentLossMetrics]:
    """The latent-learning objective: L_min + L_exp (ILPO), plus (1 - e/N) L_pre (Eq. 10).

    ``guidance`` is (cluster labels of the batch, weight) for guided ILPO-MP.
    Returns (total loss, winners of the min, metrics).
    """
    terms = latent_loss_terms(delta, logits, predictions, guidance)
    metrics = LatentLossMetrics(
        loss_min=terms.loss_min.item(),
        loss_exp=terms.loss_exp.item(),
        loss_total=terms.total.item(),
        loss_pretrain=None if terms.loss_pretrain is None else terms.loss_pretrain.item(),
        guidance_weight=terms.guidance_weight,
    )
    return terms.total, terms.winners, metrics

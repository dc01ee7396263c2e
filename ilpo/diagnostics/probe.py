"""Ground-truth probe: does the greedy latent action carry the expert's action? (diagnostics)

Where a dataset has the expert's actions, a fixed slice of its states is set aside once
(``action_probe``); at each logging window the latent policy's greedy latent on that slice is
compared with the expert's action: normalized mutual information (NMI, arithmetic mean of the
two entropies, as scikit-learn's default) and purity (the fraction of samples whose latent's
most frequent action is theirs). The actions live only here: they are never fed to training,
the probe only reads the model (under ``torch.no_grad``).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from typing import Protocol

import numpy as np
import torch

from ilpo.data.datasets import Dataset


class LatentPolicy(Protocol):
    """What a probe reads of a model: a ``LatentModel``, ``PixelLatentModel`` or
    ``LatentEnsemble`` (its ``size`` seeds on a leading axis)."""

    def parameters(self, recurse: bool = True) -> Iterator[torch.nn.Parameter]: ...

    def encode(self, states: torch.Tensor) -> torch.Tensor: ...

    def policy_logits(self, code: torch.Tensor) -> torch.Tensor: ...


def contingency(latents: np.ndarray, actions: np.ndarray) -> np.ndarray:
    """(max latent + 1, max action + 1) counts of (latent, action) pairs (non-negative ints)."""
    latents, actions = np.asarray(latents, dtype=np.int64), np.asarray(actions, dtype=np.int64)
    if latents.size == 0:
        return np.zeros((0, 0), dtype=np.int64)
    n_a = int(actions.max()) + 1
    n_l = int(latents.max()) + 1
    return np.bincount(latents * n_a + actions, minlength=n_l * n_a).reshape(n_l, n_a)


def _entropy(counts: np.ndarray) -> float:
    p = counts[counts > 0] / counts.sum()
    return float(-(p * np.log(p)).sum())


def _table_information(table: np.ndarray) -> float:
    """I(row; column) in nats of a contingency table with at least one count."""
    joint = table / table.sum()
    outer = np.outer(joint.sum(axis=1), joint.sum(axis=0))
    nz = joint > 0
    return float((joint[nz] * np.log(joint[nz] / outer[nz])).sum())


def discrete_mutual_information(latents: np.ndarray, actions: np.ndarray) -> float:
    """I(latent; action) in nats of two integer label arrays (0 when empty)."""
    table = contingency(latents, actions)
    return _table_information(table) if table.sum() else 0.0


def normalized_mutual_information(latents: np.ndarray, actions: np.ndarray) -> float:
    """I(latent; action) / mean(H(latent), H(action)); 0 when either is constant."""
    table = contingency(latents, actions)
    n = table.sum()
    if n == 0:
        return 0.0
    h_l, h_a = _entropy(table.sum(axis=1)), _entropy(table.sum(axis=0))
    if h_l == 0.0 or h_a == 0.0:
        return 0.0
    return max(0.0, _table_information(table) / ((h_l + h_a) / 2))


def purity(latents: np.ndarray, actions: np.ndarray) -> float:
    """Fraction of samples whose latent's most frequent action is their own."""
    table = contingency(latents, actions)
    n = table.sum()
    return float(table.max(axis=1).sum() / n) if n else 0.0


def probe_due(step: int, total: int, every: int, log_every: int) -> bool:
    """Whether the logging window ending at ``step`` scores the probe (one in ``every`` steps:
    its forward pass over the slice costs about as much as a few training steps)."""
    return step % every < log_every or step == total


@dataclass(frozen=True)
class ActionProbe:
    """A fixed slice of states and the expert's actions there."""

    states: torch.Tensor
    """(P, obs_dim) float32 flat states, or (P, H, W, C) uint8 frames for an image model."""
    actions: np.ndarray

    def greedy_latents(self, model: LatentPolicy) -> np.ndarray:
        """argmax_z pi(z|s) on the slice: (P,) for a LatentModel, (S, P) for an ensemble."""
        dtype = next(model.parameters()).dtype
        device = next(model.parameters()).device
        # Frames stay uint8: the image model scales them itself.
        states = (
            self.states.to(device)
            if self.states.dtype == torch.uint8
            else self.states.to(device, dtype)
        )
        with torch.no_grad():
            size = getattr(model, "size", None)
            if isinstance(size, int):  # a LatentEnsemble: (S, P, obs)
                x = states.expand(size, *states.shape)
                logits = model.policy_logits(model.encode(x))
            else:
                logits = model.policy_logits(model.encode(states))
        return logits.argmax(dim=-1).cpu().numpy()

    def scores(self, latents: np.ndarray) -> dict[str, float]:
        return {
            "probe_nmi": normalized_mutual_information(latents, self.actions),
            "probe_purity": purity(latents, self.actions),
        }


def action_probe(dataset: Dataset, size: int, seed: int = 0) -> ActionProbe | None:
    """The probe of ``dataset`` (``size`` states drawn once with ``seed``), or None when the
    dataset has no actions or ``size`` is 0."""
    actions = dataset.ground_truth_actions()
    if actions is None or size <= 0:
        return None
    n = len(dataset)
    idx = np.sort(np.random.default_rng(seed).permutation(n)[: min(size, n)])
    states = np.asarray(dataset.transitions.states)[idx]
    if states.dtype == np.uint8 and states.ndim == 4:  # pixel frames, as the image model takes them
        held = torch.as_tensor(states)
    else:
        held = torch.as_tensor(states.reshape(len(idx), -1), dtype=torch.float32)
    return ActionProbe(held, np.asarray(actions)[idx].astype(np.int64))

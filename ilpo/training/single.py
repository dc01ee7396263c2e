"""The two offline training phases, each one loop from top to bottom.

- ``pretrain``: ILPO-MP's pre-training on cluster pseudo-labels (Algorithm 1, Eq. 9).
- ``learn_latent_policy``: ILPO's latent policy learning (Eqs. 5, 6), optionally guided by
  the decaying pre-training term (Eq. 10).

Both read only states and next states (``Transitions``); ground-truth actions never reach them.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

import numpy as np
import torch

from ilpo.config import CollapseConfig, LatentConfig, PretrainConfig
from ilpo.data.datasets import Transitions
from ilpo.data.pixels import is_pixel_data
from ilpo.diagnostics.collapse import (
    CollapseDetector,
    latent_histogram,
    policy_entropies,
    usage_entropy,
)
from ilpo.diagnostics.probe import ActionProbe, probe_due
from ilpo.diagnostics.signals import LatentWindow
from ilpo.losses import guidance_weight, latent_losses, pretrain_loss
from ilpo.networks.pixel import PixelBatches, PixelLatentModel
from ilpo.networks.vector import LatentModel
from ilpo.training.adam import Adam
from ilpo.training.callbacks import Callback, TrainingStopped, check_step
from ilpo.training.sinks import MetricsSink

log = logging.getLogger(__name__)


@dataclass
class MetricWindow:
    """Averages scalar metrics and sums per-latent counts over a logging window."""

    n_latents: int
    sums: dict[str, float] = field(default_factory=dict)
    counts: dict[str, torch.Tensor] = field(default_factory=dict)
    steps: int = 0

    def add(self, scalars: dict[str, float], **histograms: torch.Tensor) -> None:
        self.steps += 1
        for key, value in scalars.items():
            self.sums[key] = self.sums.get(key, 0.0) + value
        self.add_counts(**histograms)

    def add_counts(self, **histograms: torch.Tensor) -> None:
        """Adds per-latent counts without counting a step (counts summed elsewhere)."""
        for key, hist in histograms.items():
            prev = self.counts.get(key)
            self.counts[key] = hist if prev is None else prev + hist

    def flush(self, prefix: str) -> dict[str, float]:
        out = {f"{prefix}/{k}": v / self.steps for k, v in self.sums.items()}
        for key, hist in self.counts.items():
            fractions = hist.double() / hist.sum().clamp_min(1)
            out.update({f"{prefix}/{key}/{z}": float(f) for z, f in enumerate(fractions)})
        self.sums.clear()
        self.counts.clear()
        self.steps = 0
        return out


def as_tensors(
    data: Transitions, dtype: torch.dtype = torch.float32
) -> tuple[torch.Tensor, torch.Tensor]:
    """(states, deltas) as flat tensors (float32, or the model's dtype)."""
    states = torch.as_tensor(data.states, dtype=torch.float32).reshape(len(data), -1)
    deltas = torch.as_tensor(data.deltas, dtype=torch.float32)
    return states.to(dtype), deltas.to(dtype)


class TensorBatches:
    """Vector transitions as flat tensors (``as_tensors``), indexed per batch."""

    def __init__(self, data: Transitions, dtype: torch.dtype) -> None:
        self.states, self.deltas = as_tensors(data, dtype)

    def batch(self, idx: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.states[idx], self.deltas[idx]


def training_batches(data: Transitions, dtype: torch.dtype) -> TensorBatches | PixelBatches:
    """(states, delta targets) per batch: pixel frames stay uint8 and are scaled batch by
    batch (never the N x 8192 float deltas); vectors are flat float tensors."""
    if is_pixel_data(data):
        return PixelBatches(data.states, data.next_states)
    return TensorBatches(data, dtype)


def steps_per_epoch(n: int, batch_size: int) -> int:
    return math.ceil(n / batch_size)


def adam(model: torch.nn.Module, lr: float, beta1: float) -> Adam:
    # fused: one kernel for all parameters instead of a few ops per tensor (same arithmetic)
    return Adam(model.parameters(), lr=lr, betas=(beta1, 0.999), fused=True)


class CollapseStop(TrainingStopped):
    """A run stopped by its collapse policy (``collapse.on_collapse = "stop"``)."""

    def __init__(self, message: str, detector: CollapseDetector) -> None:
        super().__init__(message)
        self.detector = detector


def report_collapse_event(
    event: str | None,
    detector: CollapseDetector,
    collapse: CollapseConfig,
    callback: Callback,
    step: int,
    epoch: int,
    who: str = "",
) -> str | None:
    """Sends a detector's alarm change to the callback; returns why the run must stop (the
    collapse policy says ``stop``), or None."""
    if event == "collapse":
        message = f"mode collapse at latent step {step} (epoch {epoch}): {detector.alarm_reason()}"
        log.warning("%s%s", who, message)
        callback.on_event("collapse", message)
        if collapse.on_collapse == "stop":
            return f"stopped on mode collapse at latent step {step} (collapse.on_collapse=stop)"
    elif event == "recovered":
        callback.on_event("recovered", f"latent usage recovered at step {step}")
    return None


def window_signals(
    signals: dict[str, torch.Tensor], scores: dict[str, float] | None = None
) -> dict[str, float]:
    """One run's window signals as floats (``scores``: the ground-truth probe's, if any)."""
    out = {key: float(value) for key, value in signals.items()}
    out.update(scores or {})
    return out


def pretrain(
    model: LatentModel | PixelLatentModel,
    data: Transitions,
    labels: np.ndarray,
    config: PretrainConfig,
    *,
    seed: int,
    sink: MetricsSink,
    callback: Callback,
    log_every: int,
) -> dict[str, float]:
    """Trains pi and G end to end on the cluster labels z^1 (Eq. 9). Returns final metrics."""
    batches = training_batches(data, model.policy_head.weight.dtype)
    z1 = torch.as_tensor(labels, dtype=torch.int64)
    n, per_epoch = len(data), steps_per_epoch(len(data), config.batch_size)
    total = config.epochs * per_epoch
    optimizer = adam(model, config.lr, config.beta1)
    generator = torch.Generator().manual_seed(seed)
    window = MetricWindow(model.n_latents)
    last: dict[str, float] = {}
    callback.on_phase_start("pretrain", total)
    model.train()
    step = 0
    for epoch in range(config.epochs):
        for idx in torch.randperm(n, generator=generator).split(config.batch_size):
            (s, delta), labels_b = batches.batch(idx), z1[idx]
            logits, predictions = model(s)
            probs = logits.softmax(dim=1)
            # Eq. 9: the label picks the mode of G to train and is pi's one-hot target.
            loss_dyn, loss_pol = pretrain_loss(delta, predictions, labels_b, probs)
            loss = loss_dyn + loss_pol
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()

            step += 1
            choices = logits.detach().argmax(dim=1)
            hist = latent_histogram(choices, model.n_latents)
            window.add(
                {
                    "loss_dynamics": loss_dyn.item(),
                    "loss_policy": loss_pol.item(),
                    "loss_total": loss.item(),
                    "label_accuracy": float((choices == labels_b).float().mean()),
                    "unique_latents": float((hist > 0).sum()),
                },
                usage=hist,
            )
            if step % log_every == 0 or step == total:
                last = window.flush("pretrain")
                last.update({"pretrain/epoch": float(epoch), "pretrain/progress": step / total})
                sink.write(step, last)
            check_step(callback, "pretrain", step, total)
    callback.on_phase_end("pretrain")
    return last


def learn_latent_policy(
    model: LatentModel | PixelLatentModel,
    data: Transitions,
    config: LatentConfig,
    collapse: CollapseConfig,
    *,
    seed: int,
    sink: MetricsSink,
    callback: Callback,
    log_every: int,
    guidance_labels: np.ndarray | None = None,
    probe: ActionProbe | None = None,
) -> tuple[dict[str, float], CollapseDetector]:
    """ILPO latent policy learning; with ``guidance_labels``, guided ILPO-MP (Eq. 10).

    Reports per window: each loss term, unique latent actions per batch (Fig. 1b), the
    entropy of latent usage, how often each z is picked (``usage``) and wins the min of Eq. 5
    (``min_wins``), and the collapse signals of ``ilpo.diagnostics.signals`` (perplexity, idle
    steps and dead latents, choice/min-winner agreement, mutual information, mode separation).
    ``probe`` (diagnostics only) scores the greedy latents against the expert's actions; it
    only reads the model. The collapse detector sees every batch and every window.
    """
    batches = training_batches(data, model.policy_head.weight.dtype)
    z1 = None if guidance_labels is None else torch.as_tensor(guidance_labels, dtype=torch.int64)
    n, per_epoch = len(data), steps_per_epoch(len(data), config.batch_size)
    total = config.epochs * per_epoch
    optimizer = adam(model, config.lr, config.beta1)
    generator = torch.Generator().manual_seed(seed)
    detector = CollapseDetector.from_config(collapse, model.n_latents)
    window = MetricWindow(model.n_latents)
    signals = LatentWindow(model.n_latents, collapse.dead_after)
    last: dict[str, float] = {}
    callback.on_phase_start("latent", total)
    model.train()
    step = 0
    for epoch in range(config.epochs):
        weight = guidance_weight(epoch, config.epochs)  # Eq. 10: 1 - e/N
        for idx in torch.randperm(n, generator=generator).split(config.batch_size):
            s, delta = batches.batch(idx)
            logits, predictions = model(s)
            guidance = None if z1 is None else (z1[idx], weight)
            # Eqs. 5 + 6 (+ Eq. 10's weighted Eq. 9 when guided), see ilpo.losses.
            loss, winners, metrics = latent_losses(delta, logits, predictions, guidance)
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()

            step += 1
            probs = logits.detach().softmax(dim=1)
            choices = probs.argmax(dim=1)
            usage = latent_histogram(choices, model.n_latents)
            n_unique = int((usage > 0).sum())
            event = detector.update(step, n_unique)
            stop = report_collapse_event(event, detector, collapse, callback, step, epoch)
            mean_entropy = policy_entropies(probs)  # 0-dim: this batch's mean H(pi(.|s))
            signals.add(step, probs, choices, winners, usage, mean_entropy)
            scalars = metrics.values()
            scalars.update(
                unique_latents=float(n_unique),
                usage_entropy=usage_entropy(usage),
                policy_entropy=float(mean_entropy),
            )
            window.add(scalars, usage=usage, min_wins=latent_histogram(winners, model.n_latents))
            if step % log_every == 0 or step == total:
                scores = None
                if probe is not None and probe_due(step, total, collapse.probe_every, log_every):
                    scores = probe.scores(probe.greedy_latents(model))
                values = window_signals(signals.flush(step, predictions, delta), scores)
                event = detector.observe(step, values)
                stop = stop or report_collapse_event(
                    event, detector, collapse, callback, step, epoch
                )
                last = window.flush("latent")
                last.update({f"latent/{key}": value for key, value in values.items()})
                last.update(
                    {
                        "latent/epoch": float(epoch),
                        "latent/progress": step / total,
                        "latent/collapsed": float(detector.collapsed_now),
                        "latent/alarm": float(detector.alarm),
                    }
                )
                sink.write(step, last)
            if stop is not None:
                raise CollapseStop(stop, detector)
            check_step(callback, "latent", step, total)
    callback.on_phase_end("latent")
    return last, detector

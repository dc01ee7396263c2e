"""The collapse signals of any latent-action model, from its per-batch latent choices.

A model that is not ILPO (a VQ latent-action model, LAPA, a Genie-style codebook) sends, for
each training batch, the codes it picked (``choices``), or only their ``counts``; optionally
a second assignment (``winners``: ILPO's min-winners, or the nearest code of another head) and
per-sample distributions (``probs``). ``LatentMonitor`` computes the same signals with the same
functions as the ILPO loops (``ilpo.diagnostics.signals``) and feeds the same
``CollapseDetector``: a window every ``log_every`` batches. The service keeps one per run
(``app.client.StudioSink.latents``); scripts can use it directly.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import torch

from ilpo.config import CollapseConfig
from ilpo.diagnostics.collapse import CollapseDetector, usage_entropy
from ilpo.diagnostics.signals import (
    dead_latents,
    distribution_gap,
    entropy,
    idle_steps,
    last_chosen,
    mutual_information,
    normalized_perplexity,
)


@dataclass
class LatentMonitor:
    """Signals and the collapse verdict of one run's stream of latent batches."""

    n_latents: int
    config: CollapseConfig = field(default_factory=CollapseConfig)
    log_every: int = 10
    prefix: str = "latent"
    detector: CollapseDetector = field(init=False)
    last: torch.Tensor = field(init=False)
    counts: torch.Tensor = field(init=False)
    paired: torch.Tensor = field(init=False)
    """Choices of the samples sent with winners (O(|Z|): no joint table for big codebooks)."""
    winner_counts: torch.Tensor = field(init=False)
    agree: int = 0
    prob_sum: torch.Tensor = field(init=False)
    entropy_sum: float = 0.0
    prob_samples: int = 0
    batches: int = 0
    unique_sum: float = 0.0

    def __post_init__(self) -> None:
        if self.n_latents < 2:
            raise ValueError(f"n_latents must be at least 2, not {self.n_latents}")
        z = self.n_latents
        self.detector = CollapseDetector.from_config(self.config, z)
        self.last = torch.zeros(z, dtype=torch.int64)
        self.counts = torch.zeros(z, dtype=torch.int64)
        self.paired = torch.zeros(z, dtype=torch.int64)
        self.winner_counts = torch.zeros(z, dtype=torch.int64)
        self.prob_sum = torch.zeros(z, dtype=torch.float64)

    def add(
        self,
        step: int,
        *,
        choices: Sequence[int] | torch.Tensor | None = None,
        counts: Sequence[int] | torch.Tensor | None = None,
        winners: Sequence[int] | torch.Tensor | None = None,
        probs: Sequence[Sequence[float]] | torch.Tensor | None = None,
    ) -> tuple[dict[str, float] | None, list[tuple[str, str]]]:
        """One batch. Returns (the window's metrics when this batch closes a window, else
        None; the detector's events as (kind, message))."""
        z = self.n_latents
        usage, choice_t = self._usage(choices, counts)
        events: list[tuple[str, str]] = []
        n_unique = int((usage > 0).sum())
        self._event(self.detector.update(step, n_unique), step, events)
        self.last = last_chosen(self.last, usage, step)
        self.counts += usage
        self.unique_sum += n_unique
        self.batches += 1
        if winners is not None:
            if choice_t is None:
                raise ValueError("winners need the per-sample choices, not counts")
            win_t = torch.as_tensor(winners, dtype=torch.int64)
            if win_t.shape != choice_t.shape:
                raise ValueError("winners and choices must have one entry per sample")
            self._check_range(win_t)
            self.paired += torch.bincount(choice_t, minlength=z)
            self.winner_counts += torch.bincount(win_t, minlength=z)
            self.agree += int((choice_t == win_t).sum())
        if probs is not None:
            p = torch.as_tensor(probs, dtype=torch.float64)
            if p.dim() != 2 or p.shape[1] != z:
                raise ValueError(f"probs must be (batch, {z})")
            self.prob_sum += p.sum(dim=0)
            self.entropy_sum += float(entropy(p).sum())
            self.prob_samples += p.shape[0]
        if self.batches % self.log_every:
            return None, events
        return self._flush(step, events), events

    def _usage(self, choices: object, counts: object) -> tuple[torch.Tensor, torch.Tensor | None]:
        if (choices is None) == (counts is None):
            raise ValueError("send either the per-sample choices or the per-latent counts")
        if choices is not None:
            choice_t = torch.as_tensor(choices, dtype=torch.int64).flatten()
            self._check_range(choice_t)
            return torch.bincount(choice_t, minlength=self.n_latents), choice_t
        usage = torch.as_tensor(counts, dtype=torch.int64)
        if usage.shape != (self.n_latents,) or bool((usage < 0).any()):
            raise ValueError(f"counts must be {self.n_latents} non-negative integers")
        return usage, None

    def _check_range(self, codes: torch.Tensor) -> None:
        if codes.numel() and (int(codes.min()) < 0 or int(codes.max()) >= self.n_latents):
            raise ValueError(f"latent codes must lie in 0..{self.n_latents - 1}")

    def _flush(self, step: int, events: list[tuple[str, str]]) -> dict[str, float]:
        idle = idle_steps(self.last, step)
        total = self.counts.sum().clamp_min(1)
        values: dict[str, float] = {
            "unique_latents": self.unique_sum / self.batches_in_window(),
            "usage_entropy": usage_entropy(self.counts),
            "perplexity": float(normalized_perplexity(self.counts)),
            "dead_latents": float(dead_latents(idle, self.config.dead_after)),
        }
        if paired := int(self.paired.sum()):
            values["agreement"] = self.agree / paired
            values["choice_winner_gap"] = float(distribution_gap(self.paired, self.winner_counts))
        if self.prob_samples:
            n = self.prob_samples
            mean_h = torch.tensor(self.entropy_sum / n)
            values["mutual_information"] = float(mutual_information(self.prob_sum / n, mean_h))
            values["policy_entropy"] = float(mean_h)
        self._event(self.detector.observe(step, values), step, events)
        out = {f"{self.prefix}/{k}": v for k, v in values.items()}
        for z in range(self.n_latents):
            out[f"{self.prefix}/usage/{z}"] = float(self.counts[z] / total)
            out[f"{self.prefix}/idle/{z}"] = float(idle[z])
        out[f"{self.prefix}/collapsed"] = float(self.detector.collapsed_now)
        out[f"{self.prefix}/alarm"] = float(self.detector.alarm)
        self.counts.zero_()
        self.paired.zero_()
        self.winner_counts.zero_()
        self.agree = 0
        self.prob_sum.zero_()
        self.entropy_sum, self.prob_samples, self.unique_sum = 0.0, 0, 0.0
        return out

    def batches_in_window(self) -> int:
        return (self.batches - 1) % self.log_every + 1

    def _event(self, event: str | None, step: int, events: list[tuple[str, str]]) -> None:
        if event == "collapse":
            reason = self.detector.alarm_reason()
            events.append(("collapse", f"mode collapse at step {step}: {reason}"))
        elif event == "recovered":
            events.append(("recovered", f"latent usage recovered at step {step}"))

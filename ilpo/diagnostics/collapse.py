"""Seeing mode collapse while it happens (paper Sec. 3.2, Fig. 1b).

The number of unique latent actions that the latent policy picks in a batch drops to 1 when
the dynamics model explains the data with one mode. ``CollapseDetector`` flags a run whose
batches stay at or below a threshold for a window of consecutive steps.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import torch

from ilpo.summary import INTERMITTENT_FRACTION, CollapseVerdict


def unique_latents(latents: torch.Tensor) -> int:
    """Number of distinct latent actions in a batch of argmax choices."""
    return int(torch.unique(latents).numel())


def latent_histogram(latents: torch.Tensor, n_latents: int) -> torch.Tensor:
    """Counts per latent action of a batch of choices, shape (n_latents,)."""
    return torch.bincount(latents.flatten(), minlength=n_latents)


def usage_entropy(counts: torch.Tensor) -> float:
    """Entropy (nats) of the empirical latent usage; 0 when collapsed, log |Z| when uniform."""
    p = counts.double() / counts.sum().clamp_min(1)
    p = p[p > 0]
    return float(-(p * p.log()).sum())


def policy_entropy(probs: torch.Tensor) -> float:
    """Mean entropy (nats) of pi(.|s) over a batch: how confident the latent policy is."""
    return float(-(probs * probs.clamp_min(1e-12).log()).sum(dim=1).mean())


def latent_histograms(latents: torch.Tensor, n_latents: int) -> torch.Tensor:
    """``latent_histogram`` of each row: (S, B) choices -> (S, n_latents) counts."""
    return torch.nn.functional.one_hot(latents, n_latents).sum(dim=-2)


def usage_entropies(counts: torch.Tensor) -> torch.Tensor:
    """``usage_entropy`` of each row of (S, n_latents) counts, as a float64 tensor (S,)."""
    p = counts.double() / counts.sum(dim=-1, keepdim=True).clamp_min(1)
    return -torch.special.xlogy(p, p).sum(dim=-1)  # 0 log 0 = 0, as p[p > 0] above


def policy_entropies(probs: torch.Tensor) -> torch.Tensor:
    """``policy_entropy`` of each seed's batch: (S, B, Z) probs -> (S,)."""
    return -(probs * probs.clamp_min(1e-12).log()).sum(dim=-1).mean(dim=-1)


@dataclass
class CollapseDetector:
    """Flags a collapse after ``window`` consecutive batches with <= ``threshold`` latents.

    ``update`` returns ``"collapse"`` on the step the window fills, ``"recovered"`` on the
    first healthy batch after a flagged collapse, and None otherwise. It also counts, over the
    whole phase, the batches at the threshold and those inside a flagged collapse, so that the
    verdict describes the phase and not its last batch.
    """

    threshold: int = 1
    window: int = 500
    streak: int = 0
    longest_streak: int = 0
    first_collapse_step: int | None = None
    collapsed_now: bool = False
    steps: int = 0
    last_unique: int = 0
    collapses: int = 0
    low_batches: int = 0
    """Batches with at most ``threshold`` unique latents."""
    flagged_batches: int = 0
    """Batches inside a flagged collapse (the window that triggered it included)."""
    recent: deque[int] = field(default_factory=deque)
    """Unique latents of the last ``window`` batches."""

    def update(self, step: int, n_unique: int) -> str | None:
        self.steps += 1
        self.last_unique = n_unique
        self.recent.append(n_unique)
        if len(self.recent) > self.window:
            self.recent.popleft()
        if n_unique <= self.threshold:
            self.low_batches += 1
            self.streak += 1
            self.longest_streak = max(self.longest_streak, self.streak)
            if self.collapsed_now:
                self.flagged_batches += 1
            elif self.streak == self.window:
                self.collapsed_now = True
                self.collapses += 1
                self.flagged_batches += self.window
                if self.first_collapse_step is None:
                    self.first_collapse_step = step - self.window + 1
                return "collapse"
            return None
        self.streak = 0
        if self.collapsed_now:
            self.collapsed_now = False
            return "recovered"
        return None

    def verdict(self) -> CollapseVerdict:
        """The phase's verdict, from all of its batches."""
        n = max(self.steps, 1)
        low, flagged = self.low_batches / n, self.flagged_batches / n
        end = sum(self.recent) / len(self.recent) if self.recent else 0.0
        at = f"<= {self.threshold} latent action(s)"
        if self.steps == 0:
            state, text = "not-run", "no latent learning steps were run"
        elif self.collapsed_now:
            state = "collapsed"
            text = (
                f"mode collapse: the latent policy used {at} per batch for the last "
                f"{self.streak} batches (since step {self.step_of_streak_start() + 1}); "
                f"{flagged:.0%} of all batches were in a collapse"
            )
        elif self.first_collapse_step is not None:
            state = "recovered"
            text = (
                f"collapsed from step {self.first_collapse_step} ({self.collapses} time(s), "
                f"{flagged:.0%} of batches), then recovered: {end:.1f} unique latent actions "
                f"per batch over the last {len(self.recent)} batches"
            )
        elif low >= INTERMITTENT_FRACTION:
            state = "intermittent"
            text = (
                f"no sustained collapse, but {low:.0%} of batches used {at}; "
                f"{end:.1f} unique latent actions per batch over the last {len(self.recent)}"
            )
        else:
            state = "healthy"
            text = (
                f"no mode collapse: {end:.1f} unique latent actions per batch over the last "
                f"{len(self.recent)} batches; {low:.0%} of batches used {at}"
            )
        return CollapseVerdict(
            state=state,
            collapsed=self.collapsed_now,
            ever_collapsed=self.first_collapse_step is not None,
            first_collapse_step=self.first_collapse_step,
            collapsed_fraction=low,
            flagged_fraction=flagged,
            longest_streak=self.longest_streak,
            final_unique_latents=self.last_unique,
            mean_unique_latents_end=end,
            steps=self.steps,
            threshold=self.threshold,
            window=self.window,
            verdict=text,
        )

    def step_of_streak_start(self) -> int:
        return self.steps - self.streak

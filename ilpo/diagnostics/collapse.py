"""Seeing mode collapse while it happens (paper Sec. 3.2, Fig. 1b).

The number of unique latent actions that the latent policy picks in a batch drops to 1 when
the dynamics model explains the data with one mode. ``CollapseDetector`` flags a run whose
batches stay at or below a threshold for a window of consecutive steps.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch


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


@dataclass
class CollapseDetector:
    """Flags a collapse after ``window`` consecutive batches with <= ``threshold`` latents.

    ``update`` returns ``"collapse"`` on the step the window fills, ``"recovered"`` on the
    first healthy batch after a flagged collapse, and None otherwise.
    """

    threshold: int = 1
    window: int = 500
    streak: int = 0
    longest_streak: int = 0
    first_collapse_step: int | None = None
    collapsed_now: bool = False
    steps: int = 0
    last_unique: int = 0
    collapses: int = field(default=0)

    def update(self, step: int, n_unique: int) -> str | None:
        self.steps += 1
        self.last_unique = n_unique
        if n_unique <= self.threshold:
            self.streak += 1
            self.longest_streak = max(self.longest_streak, self.streak)
            if self.streak == self.window:
                self.collapsed_now = True
                self.collapses += 1
                if self.first_collapse_step is None:
                    self.first_collapse_step = step - self.window + 1
                return "collapse"
            return None
        self.streak = 0
        if self.collapsed_now:
            self.collapsed_now = False
            return "recovered"
        return None

    def verdict(self) -> dict[str, object]:
        """The run's collapse verdict: collapsed if it was still collapsed at the end."""
        if self.collapsed_now:
            text = (
                f"mode collapse: the latent policy used <= {self.threshold} latent action(s) for "
                f"the last {self.streak} batches (since step {self.step_of_streak_start()})"
            )
        elif self.first_collapse_step is not None:
            text = (
                f"collapsed at step {self.first_collapse_step} but recovered; "
                f"the last batch used {self.last_unique} latent actions"
            )
        elif self.steps == 0:
            text = "no latent learning steps were run"
        else:
            text = f"no collapse: the last batch used {self.last_unique} latent actions"
        return {
            "collapsed": self.collapsed_now,
            "ever_collapsed": self.first_collapse_step is not None,
            "first_collapse_step": self.first_collapse_step,
            "longest_streak": self.longest_streak,
            "final_unique_latents": self.last_unique,
            "threshold": self.threshold,
            "window": self.window,
            "verdict": text,
        }

    def step_of_streak_start(self) -> int:
        return self.steps - self.streak

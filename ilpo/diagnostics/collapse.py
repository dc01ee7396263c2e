"""Seeing mode collapse while it happens (paper Sec. 3.2, Fig. 1b).

The number of unique latent actions that the latent policy picks in a batch drops to 1 when
the dynamics model explains the data with one mode. ``CollapseDetector`` flags a run whose
batches stay at or below a threshold for a window of consecutive steps; with ``observe`` it
also watches the logging windows' signals (``ilpo.diagnostics.signals``: perplexity, dead
latents, mutual information, mode separation, ...), each with its own rule, and raises the
alarm when the unique latents or a quorum of voting signals say collapse. Its verdict lists
the evidence: every signal, its last value, since when it is flagged (docs/diagnostics.md).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import torch

from ilpo.config import CollapseConfig
from ilpo.summary import (
    INTERMITTENT_FRACTION,
    CollapseEvidence,
    CollapseState,
    CollapseVerdict,
)

USAGE_SIGNALS = ("perplexity", "dead_latents")
"""Signals of the latent usage itself: a quorum is a collapse only with one of them."""
USELESS_SIGNALS = ("mutual_information", "mode_separation", "probe_nmi")
"""Signals that, flagged while usage is diverse, make a run ``uninformative``."""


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
class SignalFlag:
    """One window signal's rule and its flag state over the phase."""

    name: str
    rule: str
    test: Callable[[float], bool]
    votes: bool
    patience: int
    streak: int = 0
    streak_start: int | None = None
    flagged: bool = False
    first_flagged_step: int | None = None
    value: float | None = None
    misses: int = 0
    """Windows in a row a flagged signal has not met its rule: it clears at ``patience``, as
    it took ``patience`` to raise it (one window above the rule is no recovery)."""

    def observe(self, step: int, value: float) -> None:
        self.value = value
        if not self.test(value):
            if self.flagged:
                self.misses += 1
                if self.misses < self.patience:
                    return
            self.streak, self.streak_start, self.flagged, self.misses = 0, None, False, 0
            return
        self.misses = 0
        if self.streak == 0:
            self.streak_start = step
        self.streak += 1
        if self.streak >= self.patience and not self.flagged:
            self.flagged = True
            if self.first_flagged_step is None:
                self.first_flagged_step = step

    def evidence(self) -> CollapseEvidence:
        return CollapseEvidence(
            signal=self.name,
            rule=self.rule,
            votes=self.votes,
            flagged=self.flagged,
            value=self.value,
            first_flagged_step=self.first_flagged_step,
            since=self.streak_start if self.flagged else None,
        )


def signal_flags(config: CollapseConfig, n_latents: int) -> dict[str, SignalFlag]:
    """The window signals' rules of ``config`` for a model with ``n_latents`` latents."""
    log_z = math.log(max(n_latents, 2))
    windows = f"for {config.patience} window(s)"
    alive_max = max(n_latents - config.threshold, 1)  # a threshold >= |Z| keeps one alive
    rules: dict[str, tuple[str, Callable[[float], bool]]] = {
        "perplexity": (
            f"exp(H) <= {config.effective_latents_below:g} latents {windows}",
            lambda v: v * n_latents <= config.effective_latents_below,
        ),
        "dead_latents": (
            f">= {alive_max} latents unchosen for {config.dead_after} steps {windows}",
            lambda v: v >= alive_max,
        ),
        "mutual_information": (
            f"<= {config.mi_below:g} log|Z| {windows}",
            lambda v: v <= config.mi_below * log_z,
        ),
        "mode_separation": (
            f"<= {config.separation_below:g} mean |delta| {windows}",
            lambda v: v <= config.separation_below,
        ),
        "choice_winner_gap": (
            f"total variation >= {config.gap_above:g} {windows}",
            lambda v: v >= config.gap_above,
        ),
        "probe_nmi": (
            f"NMI <= {config.probe_nmi_below:g} {windows}",
            lambda v: v <= config.probe_nmi_below,
        ),
    }
    return {
        name: SignalFlag(name, rule, test, name in config.signals, config.patience)
        for name, (rule, test) in rules.items()
    }


@dataclass
class CollapseDetector:
    """Flags a collapse after ``window`` consecutive batches with <= ``threshold`` latents.

    ``update`` returns ``"collapse"`` on the step the window fills, ``"recovered"`` once the
    alarm has been down for ``recover_windows`` logging windows (``observe``; 0: on the first
    healthy batch), and None otherwise. It also counts, over the
    whole phase, the batches at the threshold and those inside a flagged collapse, so that the
    verdict describes the phase and not its last batch.
    """

    threshold: int = 1
    window: int = 500
    streak: int = 0
    longest_streak: int = 0
    first_collapse_step: int | None = None
    first_flag_step: int | None = None
    """The step the first window filled (when the paper's signal raised its flag)."""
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
    flags: dict[str, SignalFlag] = field(default_factory=dict)
    """The window signals' rules (``signal_flags``); empty: the unique latents alone."""
    quorum: int = 0
    """Voting signals flagged together that raise the alarm (0: never)."""
    warmup: int = 0
    """Steps before the window signals are observed."""
    alarm: bool = False
    """The combined state: collapsed by the unique latents or by a quorum of signals."""
    alarm_step: int | None = None
    recover_windows: int = 0
    """Logging windows in a row without a collapse before a raised alarm is "recovered"
    (``from_config``: the signals' patience). 0: at the first batch without one. A signal
    hovering at its rule would otherwise raise and clear the alarm every window."""
    healthy_windows: int = 0
    """Logging windows in a row, up to now, without a collapse."""

    @classmethod
    def from_config(cls, config: CollapseConfig, n_latents: int) -> CollapseDetector:
        return cls(
            threshold=config.threshold,
            window=config.window,
            flags=signal_flags(config, n_latents),
            quorum=config.quorum,
            warmup=config.warmup,
            recover_windows=config.patience,
        )

    def observe(self, step: int, signals: Mapping[str, float]) -> str | None:
        """A logging window's signals; returns ``"collapse"``/``"recovered"`` on an alarm change."""
        if step > self.warmup:
            for name, value in signals.items():
                flag = self.flags.get(name)
                if flag is not None and math.isfinite(value):
                    flag.observe(step, value)
        if not self._raw():
            self.healthy_windows += 1
        return self._transition(step)

    def voting_flagged(self) -> list[str]:
        return [f.name for f in self.flags.values() if f.votes and f.flagged]

    def _quorum_met(self) -> bool:
        # Diverse usage with uninformative latents is not a collapse (it is "uninformative"):
        # a quorum needs a usage signal among its flagged signals.
        flagged = self.voting_flagged()
        usage = any(name in USAGE_SIGNALS for name in flagged)
        return self.quorum > 0 and usage and len(flagged) >= self.quorum

    def _raw(self) -> bool:
        return self.collapsed_now or self._quorum_met()

    def _transition(self, step: int) -> str | None:
        now = self._raw()
        if now:
            self.healthy_windows = 0
        if now == self.alarm:
            return None
        if not now and self.healthy_windows < self.recover_windows:
            return None  # not yet healthy for long enough: the alarm stays up
        self.alarm = now
        if now:
            self.alarm_step = step if self.alarm_step is None else self.alarm_step
            return "collapse"
        return "recovered"

    def alarm_reason(self) -> str:
        """Which signals raised the alarm, for the live event's message."""
        parts = []
        if self.collapsed_now:
            parts.append(f"<= {self.threshold} unique latent action(s) for {self.window} batches")
        flagged = self.voting_flagged()
        if flagged:
            parts.append("flagged signals: " + ", ".join(flagged))
        return "; ".join(parts)

    def update(self, step: int, n_unique: int) -> str | None:
        """One batch's unique latents; returns ``"collapse"``/``"recovered"`` on an alarm change."""
        self._update_unique(step, n_unique)
        return self._transition(step)

    def _update_unique(self, step: int, n_unique: int) -> None:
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
                    self.first_flag_step = step
            return
        self.streak = 0
        self.collapsed_now = False

    def verdict(self) -> CollapseVerdict:
        """The phase's verdict, from all of its batches and windows, with its evidence."""
        n = max(self.steps, 1)
        low, flagged = self.low_batches / n, self.flagged_batches / n
        end = sum(self.recent) / len(self.recent) if self.recent else 0.0
        at = f"<= {self.threshold} latent action(s)"
        voting = self.voting_flagged()
        useless = [
            name for name in USELESS_SIGNALS if name in self.flags and self.flags[name].flagged
        ]
        state: CollapseState
        onset: int | None = None
        if self.steps == 0:
            state, text = "not-run", "no latent learning steps were run"
        elif self.collapsed_now:
            state = "collapsed"
            onset = self.step_of_streak_start() + 1
            text = (
                f"mode collapse: the latent policy used {at} per batch for the last "
                f"{self.streak} batches (since step {onset}); "
                f"{flagged:.0%} of all batches were in a collapse"
            )
        elif self._quorum_met():
            state = "collapsed"
            since = min(s for s in (self.flags[v].streak_start for v in voting) if s is not None)
            onset = since
            text = (
                f"mode collapse by {len(voting)} signals ({', '.join(voting)}) since step "
                f"{since}, though not {self.window} batches at {at} in a row"
            )
        elif self.first_collapse_step is not None or self.alarm_step is not None:
            state = "recovered"
            first = self.first_collapse_step or self.alarm_step
            onset = first
            text = (
                f"collapsed from step {first} ({max(self.collapses, 1)} time(s), "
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
        perplexity = self.flags.get("perplexity")
        if (
            state in ("healthy", "intermittent")
            and useless
            and not (perplexity and perplexity.flagged)
        ):
            state = "uninformative"
            text = (
                f"diverse but useless: {end:.1f} unique latent actions per batch, but "
                f"{', '.join(useless)} flagged ({self._describe(useless)})"
            )
        return CollapseVerdict(
            state=state,
            collapsed=state == "collapsed",
            ever_collapsed=self.first_collapse_step is not None or self.alarm_step is not None,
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
            alarm_step=self.alarm_step,
            onset_step=onset if state in ("collapsed", "recovered") else None,
            evidence=[self._unique_evidence()] + [f.evidence() for f in self.flags.values()],
        )

    def _describe(self, names: list[str]) -> str:
        parts = []
        for name in names:
            f = self.flags[name]
            value = "n/a" if f.value is None else f"{f.value:.3g}"
            parts.append(f"{name} {value}, rule {f.rule}, since step {f.streak_start}")
        return "; ".join(parts)

    def _unique_evidence(self) -> CollapseEvidence:
        return CollapseEvidence(
            signal="unique_latents",
            rule=f"<= {self.threshold} per batch for {self.window} batches",
            votes=True,
            flagged=self.collapsed_now,
            value=float(self.last_unique) if self.steps else None,
            first_flagged_step=self.first_flag_step,
            since=self.step_of_streak_start() + 1 if self.collapsed_now else None,
        )

    def step_of_streak_start(self) -> int:
        return self.steps - self.streak

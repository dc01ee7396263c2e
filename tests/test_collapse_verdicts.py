"""The combined collapse verdict on constructed runs: healthy, collapsed, recovering,
diverse but useless; the quorum alarm; ``collapse.on_collapse = "stop"`` in both loops."""

from __future__ import annotations

from pathlib import Path

import pytest

from ilpo.config import CollapseConfig
from ilpo.diagnostics.collapse import CollapseDetector
from ilpo.running.group import run_group
from ilpo.running.pipeline import run_pipeline
from ilpo.testing import tiny_run_config

CONFIG = CollapseConfig(threshold=1, window=20, patience=2, warmup=0, dead_after=5)
HEALTHY = {
    "perplexity": 0.9,
    "dead_latents": 0.0,
    "mutual_information": 0.6,
    "mode_separation": 0.8,
    "choice_winner_gap": 0.1,
    "probe_nmi": 0.5,
}
COLLAPSED = {
    "perplexity": 1 / 3,
    "dead_latents": 2.0,
    "mutual_information": 0.0,
    "mode_separation": 0.01,
    "choice_winner_gap": 0.0,
    "probe_nmi": 0.0,
}
USELESS = {**HEALTHY, "mutual_information": 0.001, "mode_separation": 0.01, "probe_nmi": 0.01}


def replay(phases: list[tuple[int, int, dict[str, float]]], config: CollapseConfig = CONFIG):
    """Feeds (steps, unique latents per batch, window signals) phases, a window every 5 steps.
    Returns the detector and its events as (step, kind)."""
    detector = CollapseDetector.from_config(config, n_latents=3)
    events, step = [], 0
    for steps, unique, signals in phases:
        for _ in range(steps):
            step += 1
            if (event := detector.update(step, unique)) is not None:
                events.append((step, event))
            if step % 5 == 0 and (event := detector.observe(step, signals)) is not None:
                events.append((step, event))
    return detector, events


def evidence(verdict, signal: str):
    return next(e for e in verdict.evidence if e.signal == signal)


def test_healthy_run() -> None:
    detector, events = replay([(100, 3, HEALTHY)])
    verdict = detector.verdict()
    assert verdict.state == "healthy" and not verdict.collapsed and events == []
    assert verdict.evidence[0].signal == "unique_latents"
    assert not any(e.flagged for e in verdict.evidence)
    assert evidence(verdict, "perplexity").value == pytest.approx(0.9)


def test_collapsed_run_names_its_signals_and_since_when() -> None:
    detector, events = replay([(30, 3, HEALTHY), (70, 1, COLLAPSED)])
    verdict = detector.verdict()
    assert verdict.state == "collapsed" and verdict.collapsed
    # the window signals flag at the second collapsed window (step 40), the quorum raises the
    # alarm there; the unique latents fill their window of 20 at step 50
    assert events == [(40, "collapse")]
    assert verdict.alarm_step == 40
    unique = evidence(verdict, "unique_latents")
    assert unique.flagged and unique.first_flagged_step == 50 and unique.since == 31
    perplexity = evidence(verdict, "perplexity")
    assert perplexity.flagged and perplexity.since == 35 and perplexity.first_flagged_step == 40
    assert evidence(verdict, "dead_latents").flagged
    # the gap is a warning only: it neither votes nor flags here
    gap = evidence(verdict, "choice_winner_gap")
    assert not gap.votes and not gap.flagged


def test_recovering_run() -> None:
    detector, events = replay([(30, 3, HEALTHY), (70, 1, COLLAPSED), (50, 3, HEALTHY)])
    verdict = detector.verdict()
    assert verdict.state == "recovered" and verdict.ever_collapsed and not verdict.collapsed
    assert events == [(40, "collapse"), (115, "recovered")]
    # the unique latents recover at step 101 but two signals still vote collapse until they
    # miss their rules for `patience` (2) windows, at 110; the alarm then waits as many
    # windows without a collapse (issue 29 item 10: no flapping), to 115
    assert not any(e.flagged for e in verdict.evidence)


def test_diverse_but_useless_run() -> None:
    detector, events = replay([(100, 3, USELESS)])
    verdict = detector.verdict()
    assert verdict.state == "uninformative" and not verdict.collapsed
    assert "diverse but useless" in verdict.verdict
    assert "mutual_information" in verdict.verdict and "probe_nmi" in verdict.verdict
    # two voting signals (MI, separation) are flagged, but usage is diverse: no collapse alarm
    assert events == []
    assert evidence(verdict, "mutual_information").flagged
    assert evidence(verdict, "mode_separation").since == 5
    assert not evidence(verdict, "perplexity").flagged


def test_quorum_zero_is_the_unique_latents_alone() -> None:
    config = CONFIG.model_copy(update={"quorum": 0})
    detector, events = replay([(30, 3, HEALTHY), (70, 1, COLLAPSED)], config)
    assert events == [(50, "collapse")]
    assert detector.verdict().alarm_step == 50


def test_warmup_keeps_the_uniform_start_from_flagging() -> None:
    config = CONFIG.model_copy(update={"warmup": 50})
    detector, events = replay([(40, 3, USELESS), (60, 3, HEALTHY)], config)
    assert events == [] and detector.verdict().state == "healthy"


def test_on_collapse_stop_ends_a_single_run_with_its_verdict(tmp_path: Path) -> None:
    # |Z| = 2 and threshold 2: every batch is at the threshold, a window of 3 flags at step 3
    collapse = {"threshold": 2, "window": 3, "on_collapse": "stop", "quorum": 0}
    summary = run_pipeline(tiny_run_config(latents=2, collapse=collapse), tmp_path)
    assert summary.status == "stopped"
    assert summary.stopped is not None and "on mode collapse at latent step 3" in summary.stopped
    assert summary.collapse is not None and summary.collapse.state == "collapsed"
    assert summary.final_return is None


def test_on_collapse_stop_ends_a_group_member_with_its_verdict(tmp_path: Path) -> None:
    collapse = {"threshold": 2, "window": 3, "on_collapse": "stop", "quorum": 0}
    config = tiny_run_config(latents=2, collapse=collapse)
    summaries = run_group(config, [0, 1], [tmp_path / "a", tmp_path / "b"])
    for summary in summaries:
        assert summary.status == "stopped" and "on mode collapse" in (summary.stopped or "")
        assert summary.collapse is not None and summary.collapse.state == "collapsed"


def test_on_collapse_continue_is_the_default(tmp_path: Path) -> None:
    collapse = {"threshold": 2, "window": 3, "quorum": 0}
    summary = run_pipeline(tiny_run_config(latents=2, collapse=collapse), tmp_path)
    assert summary.status == "succeeded" and summary.collapse is not None
    assert summary.collapse.state == "collapsed"


def page_onset(verdict) -> int | None:
    """What the run page derived before `onset_step` (static/js/outcome.js `collapseOnset`)."""
    if verdict.state not in ("collapsed", "recovered"):
        return None
    if verdict.state == "recovered":
        return verdict.first_collapse_step or verdict.alarm_step
    unique = evidence(verdict, "unique_latents")
    if unique.flagged and unique.since is not None:
        return unique.since
    since = [
        e.since
        for e in verdict.evidence
        if e.signal != "unique_latents" and e.votes and e.flagged and e.since is not None
    ]
    return min(since) if since else None


@pytest.mark.parametrize(
    ("phases", "state", "onset"),
    [
        ([(30, 3, HEALTHY), (70, 1, COLLAPSED)], "collapsed", 31),
        # a quorum's collapse: the signals vote, the unique latents never fill a window
        ([(30, 3, HEALTHY), (15, 1, COLLAPSED), (10, 3, COLLAPSED)], "collapsed", 35),
        ([(30, 3, HEALTHY), (70, 1, COLLAPSED), (50, 3, HEALTHY)], "recovered", 31),
        ([(100, 3, HEALTHY)], "healthy", None),
        ([(100, 3, USELESS)], "uninformative", None),
    ],
)
def test_onset_step_is_the_step_the_page_showed(phases, state, onset) -> None:
    verdict = replay(phases)[0].verdict()
    assert verdict.state == state
    assert verdict.onset_step == onset == page_onset(verdict)
    if onset is not None:
        assert f"step {onset}" in verdict.verdict

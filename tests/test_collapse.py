"""The unique-latent metric and the collapse detector on constructed cases."""

from __future__ import annotations

import math

import pytest
import torch

from ilpo.config import CollapseConfig
from ilpo.diagnostics.collapse import (
    CollapseDetector,
    latent_histogram,
    unique_latents,
    usage_entropy,
)


def test_unique_latents_counts_distinct_choices() -> None:
    assert unique_latents(torch.tensor([0, 0, 0])) == 1
    assert unique_latents(torch.tensor([2, 0, 2, 1])) == 3


def test_usage_entropy_is_zero_when_collapsed_and_log_z_when_uniform() -> None:
    assert usage_entropy(latent_histogram(torch.tensor([1, 1, 1, 1]), 4)) == 0.0
    uniform = latent_histogram(torch.tensor([0, 1, 2, 3]), 4)
    assert usage_entropy(uniform) == pytest.approx(math.log(4))


def test_detector_flags_after_window_of_collapsed_batches_then_recovery() -> None:
    detector = CollapseDetector(threshold=1, window=3)
    events = [detector.update(step, n) for step, n in enumerate([2, 2, 1, 1, 1, 1, 2], start=1)]
    assert events == [None, None, None, None, "collapse", None, "recovered"]
    verdict = detector.verdict()
    assert verdict.collapsed is False
    assert verdict.ever_collapsed is True
    assert verdict.first_collapse_step == 3
    assert verdict.longest_streak == 4


def test_detector_verdict_collapsed_when_still_collapsed_at_the_end() -> None:
    detector = CollapseDetector(threshold=2, window=2)
    for step, n in enumerate([3, 2, 1, 2], start=1):
        detector.update(step, n)
    verdict = detector.verdict()
    assert verdict.collapsed is True
    assert "mode collapse" in verdict.verdict


def test_detector_does_not_flag_a_short_dip() -> None:
    detector = CollapseDetector(threshold=1, window=5)
    for step, n in enumerate([2, 1, 1, 1, 1, 2, 2], start=1):
        assert detector.update(step, n) is None
    assert detector.verdict().ever_collapsed is False


def test_verdict_counts_the_whole_phase_hand_computed() -> None:
    # 10 batches, window 3: low batches at steps 2-6 (5), flagged from step 4 -> steps 2..6
    detector = CollapseDetector(threshold=1, window=3)
    for step, n in enumerate([3, 1, 1, 1, 1, 1, 2, 3, 3, 2], start=1):
        detector.update(step, n)
    verdict = detector.verdict()
    assert verdict.state == "recovered"
    assert verdict.collapsed_fraction == pytest.approx(5 / 10)
    assert verdict.flagged_fraction == pytest.approx(5 / 10)
    assert verdict.first_collapse_step == 2
    assert verdict.mean_unique_latents_end == pytest.approx((3 + 3 + 2) / 3)
    assert "recovered" in verdict.verdict


def test_a_last_batch_at_one_latent_is_not_called_healthy() -> None:
    # The Acrobot run of issue 10: dips shorter than the window, 1 latent in the last batch.
    detector = CollapseDetector(threshold=1, window=4)
    for step, n in enumerate([1, 1, 1, 2, 1, 1, 1, 2, 1, 1, 1], start=1):
        detector.update(step, n)
    verdict = detector.verdict()
    assert verdict.state == "intermittent" and not verdict.ever_collapsed
    assert verdict.collapsed_fraction == pytest.approx(9 / 11)
    assert "no mode collapse" not in verdict.verdict


def test_healthy_verdict_reports_the_mean_of_the_last_window() -> None:
    detector = CollapseDetector(threshold=1, window=2)
    for step, n in enumerate([3, 3, 2, 4], start=1):
        detector.update(step, n)
    verdict = detector.verdict()
    assert verdict.state == "healthy" and verdict.mean_unique_latents_end == pytest.approx(3.0)
    assert verdict.final_unique_latents == 4


def test_the_alarm_does_not_flap_while_a_signal_hovers_at_its_rule() -> None:
    # issue 29 (10): collapse, recovered, collapse, recovered, collapse within seconds
    config = CollapseConfig(window=10_000, quorum=2, patience=2, warmup=0)
    detector = CollapseDetector.from_config(config, n_latents=4)
    events = []
    step = 0
    # perplexity and mutual information at their rules, with one window in three just above
    for w in range(30):
        hover = w % 3 == 2
        signals = {
            "perplexity": 0.5 if hover else 0.3,  # x4 latents: 2.0 (not flagged) or 1.2
            "mutual_information": 0.0,
        }
        for _ in range(5):
            step += 1
            events.append(detector.update(step, 1 if not hover else 2))
        events.append(detector.observe(step, signals))
    raised = [e for e in events if e is not None]
    assert raised == ["collapse"], raised
    assert detector.alarm and detector.alarm_step is not None
    # then healthy for `patience` windows in a row: recovered once, and only then
    for w in range(3):
        for _ in range(5):
            step += 1
            assert detector.update(step, 3) is None
        event = detector.observe(step, {"perplexity": 0.9, "mutual_information": 1.0})
        assert event == (None if w < config.patience - 1 else "recovered"), (w, event)
        if event:
            break


@pytest.mark.parametrize("n_latents", [2, 3, 8])
def test_the_default_detector_flags_one_latent_for_500_batches_and_never_two(
    n_latents: int,
) -> None:
    """The defaults of every run (CollapseConfig: threshold 1, window 500; paper Fig. 1b's
    line at one latent), by behaviour: a run's detector built from the default config."""
    from ilpo.config import CollapseConfig

    assert (CollapseConfig().threshold, CollapseConfig().window) == (1, 500)
    for detector in (CollapseDetector.from_config(CollapseConfig(), n_latents), CollapseDetector()):
        # two latents per batch, however long: healthy
        assert all(detector.update(step, 2) is None for step in range(1, 2001))
        # one latent per batch: flagged on the 500th batch in a row, not before
        events = [detector.update(step, 1) for step in range(2001, 2501)]
        assert events == [None] * 499 + ["collapse"]
        assert detector.verdict().first_collapse_step == 2001
        # healthy again: the bare detector recovers at once, a run's (from_config) after
        # `patience` logging windows without a collapse (no flapping alarm, issue 29.10)
        if detector.recover_windows == 0:
            assert detector.update(2501, 2) == "recovered"
        else:
            assert detector.update(2501, 2) is None
            windows = [detector.observe(2501 + w, {}) for w in range(detector.recover_windows)]
            assert windows == [None] * (detector.recover_windows - 1) + ["recovered"]

"""Each collapse signal on constructed inputs, against values computed by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from ilpo.diagnostics.probe import normalized_mutual_information, purity
from ilpo.diagnostics.signals import (
    LatentWindow,
    agreement_rate,
    batch_mutual_information,
    choice_winner_gap,
    dead_latents,
    idle_steps,
    joint_histogram,
    last_chosen,
    mode_separation,
    normalized_perplexity,
)


def test_normalized_perplexity_by_hand() -> None:
    assert float(normalized_perplexity(torch.tensor([1, 1, 1, 1]))) == pytest.approx(1.0)
    assert float(normalized_perplexity(torch.tensor([2, 2, 0, 0]))) == pytest.approx(0.5)
    assert float(normalized_perplexity(torch.tensor([4, 0, 0, 0]))) == pytest.approx(0.25)
    # p = (3/4, 1/4): H = 0.562335, exp(H) = 1.754765, / 2
    assert float(normalized_perplexity(torch.tensor([3, 1]))) == pytest.approx(0.8773827)
    # a leading seed axis gives each row's value
    rows = normalized_perplexity(torch.tensor([[2, 2, 0, 0], [4, 0, 0, 0]]))
    assert rows.tolist() == pytest.approx([0.5, 0.25])


def test_steps_since_chosen_and_dead_latents_by_hand() -> None:
    last = torch.zeros(3, dtype=torch.int64)
    last = last_chosen(last, torch.tensor([1, 0, 2]), step=1)
    last = last_chosen(last, torch.tensor([0, 0, 3]), step=2)
    assert last.tolist() == [1, 0, 2]
    idle = idle_steps(last, step=5)
    assert idle.tolist() == [4, 5, 3]
    assert int(dead_latents(idle, dead_after=4)) == 2
    assert int(dead_latents(idle, dead_after=6)) == 0


def test_choices_and_min_winners_joint_agreement_and_gap_by_hand() -> None:
    joint = joint_histogram(torch.tensor([0, 0, 1, 2]), torch.tensor([0, 1, 1, 0]), 3)
    assert joint.tolist() == [[1, 1, 0], [0, 1, 0], [1, 0, 0]]
    assert float(agreement_rate(joint)) == pytest.approx(0.5)
    # choices (1/2, 1/4, 1/4), winners (1/2, 1/2, 0): TV = (0 + 1/4 + 1/4) / 2
    assert float(choice_winner_gap(joint)) == pytest.approx(0.25)
    same = joint_histogram(torch.tensor([[2, 2], [0, 1]]), torch.tensor([[2, 2], [0, 1]]), 3)
    assert agreement_rate(same).tolist() == [1.0, 1.0]
    assert choice_winner_gap(same).tolist() == [0.0, 0.0]


def test_mutual_information_proxy_by_hand() -> None:
    confident_diverse = torch.tensor([[1.0, 0.0], [0.0, 1.0]])
    uniform = torch.tensor([[0.5, 0.5], [0.5, 0.5]])
    collapsed = torch.tensor([[1.0, 0.0], [1.0, 0.0]])
    mixed = torch.tensor([[1.0, 0.0], [0.5, 0.5]])
    assert float(batch_mutual_information(confident_diverse)) == pytest.approx(math.log(2))
    assert float(batch_mutual_information(uniform)) == pytest.approx(0.0, abs=1e-12)
    assert float(batch_mutual_information(collapsed)) == pytest.approx(0.0, abs=1e-12)
    # H((3/4, 1/4)) - (0 + log 2) / 2 = 0.562335 - 0.346574
    assert float(batch_mutual_information(mixed)) == pytest.approx(0.2157616, abs=1e-6)
    seeds = batch_mutual_information(torch.stack([confident_diverse, uniform]))
    assert seeds.tolist() == pytest.approx([math.log(2), 0.0], abs=1e-12)


def test_mode_separation_by_hand() -> None:
    two = torch.tensor([[[0.0, 0.0], [3.0, 4.0]]])  # (B=1, Z=2, D=2): distance 5
    assert float(mode_separation(two, torch.tensor([[1.0, 0.0]]))) == pytest.approx(5.0)
    # Z=3: distances 5, 0, 5 -> mean 10/3; mean |delta| = 2
    three = torch.tensor([[[0.0, 0.0], [3.0, 4.0], [0.0, 0.0]]])
    assert float(mode_separation(three, torch.tensor([[0.0, 2.0]]))) == pytest.approx(5 / 3)
    same = torch.ones(4, 3, 2)  # every z predicts the same delta: collapse in G
    assert float(mode_separation(same, torch.ones(4, 2))) == 0.0
    seeds = mode_separation(torch.stack([two, two * 2]), torch.ones(2, 1, 2))
    assert seeds.tolist() == pytest.approx([5 / math.sqrt(2), 10 / math.sqrt(2)])


def test_probe_nmi_and_purity_by_hand() -> None:
    assert normalized_mutual_information(np.array([0, 0, 1, 1]), np.array([1, 1, 0, 0])) == 1.0
    assert normalized_mutual_information(np.array([0, 0, 0, 0]), np.array([0, 1, 0, 1])) == 0.0
    independent = normalized_mutual_information(np.array([0, 1, 0, 1]), np.array([0, 0, 1, 1]))
    assert independent == pytest.approx(0.0, abs=1e-12)
    # p(l) = (3/4, 1/4), p(a) = (1/2, 1/2): I = 0.215762, mean entropy 0.627741
    value = normalized_mutual_information(np.array([0, 0, 0, 1]), np.array([0, 0, 1, 1]))
    assert value == pytest.approx(0.3437110, abs=1e-6)
    assert purity(np.array([0, 0, 0, 1]), np.array([0, 0, 1, 1])) == pytest.approx(0.75)
    assert purity(np.array([0, 0, 0, 0]), np.array([0, 1, 2, 2])) == pytest.approx(0.5)


def test_latent_window_accumulates_a_window_by_hand() -> None:
    window = LatentWindow(n_latents=2, dead_after=2)
    # step 1: both samples choose z=0, winners 0 and 1; step 2: choices 0 and 1, winners 0, 1
    p1 = torch.tensor([[1.0, 0.0], [1.0, 0.0]])
    zero = torch.tensor(0.0)  # one-hot policies: no per-sample entropy
    window.add(1, p1, torch.tensor([0, 0]), torch.tensor([0, 1]), torch.tensor([2, 0]), zero)
    p2 = torch.tensor([[1.0, 0.0], [0.0, 1.0]])
    window.add(2, p2, torch.tensor([0, 1]), torch.tensor([0, 1]), torch.tensor([1, 1]), zero)
    pred = torch.tensor([[[0.0, 0.0], [3.0, 4.0]]])
    out = window.flush(3, pred, torch.tensor([[1.0, 0.0]]))
    # choices over the window (3, 1): H(3/4, 1/4) -> exp / 2
    assert float(out["perplexity"]) == pytest.approx(0.8773827)
    assert float(out["agreement"]) == pytest.approx(3 / 4)
    # choices (3/4, 1/4), winners (1/2, 1/2): TV 1/4
    assert float(out["choice_winner_gap"]) == pytest.approx(0.25)
    # mean policy (3/4, 1/4), every sample one-hot: MI = H(3/4, 1/4)
    assert float(out["mutual_information"]) == pytest.approx(0.5623351)
    assert float(out["mode_separation"]) == pytest.approx(5.0)
    assert float(out["idle/0"]) == 1.0 and float(out["idle/1"]) == 1.0
    assert float(out["dead_latents"]) == 0.0
    # the window restarts, the idle steps carry over
    out = window.flush(4, pred, torch.tensor([[1.0, 0.0]]))
    assert float(out["idle/1"]) == 2.0 and float(out["dead_latents"]) == 2.0


def test_discrete_mutual_information_of_labels_and_actions() -> None:
    from ilpo.diagnostics.probe import discrete_mutual_information

    actions = np.array([0, 1, 2, 0, 1, 2])
    # a label that is the action carries all of its entropy; one independent of it none
    assert np.isclose(discrete_mutual_information(actions, actions), np.log(3))
    assert np.isclose(discrete_mutual_information(np.array([0, 0, 0, 1, 1, 1]), actions), 0.0)

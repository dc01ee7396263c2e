"""Table 1 and Table 2 under other analysis settings (variants), and why they differ.

A ``TableVariant`` is one measured row of ``ilpo analyze`` (``experiments/table_variants.py``
writes them): the paper's setting, more samples, a standardized state, the noisy expert, ...
``table_reasons`` says, per environment and generated from the rows, how far the paper-setting
row is from the paper's tables and which measured change comes closest.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Literal

from ilpo.config import ExpertKind
from ilpo.environments.observation import ObservationSpace
from ilpo.paper.checks import EXPERT_ORDER, _fmt, _Frozen
from ilpo.paper.tables import OUR_PONG, PAPER_PONG, PAPER_TABLE1, PAPER_TABLE2

TABLE1_TOLERANCE = 0.1
"""|ours - paper| of a Table 1 disparity that counts as the same value."""

TABLE_ENVS: tuple[str, ...] = tuple(PAPER_TABLE1)

LIKELY_VARIANTS: dict[str, str] = {
    "paper": "expert",
    "samples-50k": "expert-50k",
    "noisy-50k": "noisy-paper-expert-50k",
}
"""The paper setting's rows the claims read -> the rows of the setup the paper most likely ran
(issue 27's favoured setup): the states in the expert's own observation space, the noisy
expert at the noise that scores the paper's noisy return."""


def changed_envs(envs: Sequence[str]) -> list[str]:
    """Those of ``envs`` where the setup the paper most likely ran differs from the paper as
    written: their experts were trained on normalised observations (the RL Zoo's
    VecNormalize; MountainCar, Acrobot, and the stochastic MountainCar that shares its
    expert)."""
    from ilpo.experts.normalization import expert_statistics

    return [env for env in envs if expert_statistics(env) is not None]


def as_likely_rows(rows: Sequence[TableVariant], envs: Sequence[str]) -> list[TableVariant]:
    """``rows`` with, for each of ``envs`` (those whose expert normalised what it saw), the
    favoured setup's rows under the paper setting's variant ids, so that the claims read them
    as they read the paper setting's. A favoured row not measured yet leaves its place empty
    (the claim says the row is missing), never the row as written."""
    by_key = {(r.env, r.variant): r for r in rows}
    out = []
    for r in rows:
        if r.env not in envs:
            out.append(r)
        elif r.variant in LIKELY_VARIANTS:
            swap = by_key.get((r.env, LIKELY_VARIANTS[r.variant]))
            if swap is not None:
                out.append(swap.model_copy(update={"variant": r.variant}))
    return out


class TableVariant(_Frozen):
    """One measured row of Table 1 / Table 2 under one analysis setting (a variant)."""

    env: str
    """The paper's environment the row is compared with."""
    variant: str
    """Variant id: paper, samples-50k, first-5k, standardized, noisy, stochastic, ..."""
    label: str
    """What differs from the paper's setting, in words."""
    data_env: str
    """Environment the data was recorded in (a stochastic variant, say)."""
    expert: ExpertKind
    expert_seed: int = 0
    """PPO seed of the expert (0: the shipped one)."""
    samples: int
    """Transitions analysed."""
    of: int
    """Transitions recorded."""
    subset: Literal["random", "first", "all"]
    standardized: bool = False
    dropped_dims: list[int] = []
    observation: ObservationSpace = "raw"
    """The space the states are analysed in, as a run's ``observation`` (issue 27)."""
    noise: float | None = None
    """The noisy expert's probability of a random action (None: the default, 0.2)."""
    state_action: float | None = None
    transition_action: float | None = None
    chosen_k: int
    min_transitions_vs_clusters: float
    clusterable: bool
    expert_return: float | None = None
    seconds: float


def _closest(rows: Sequence[TableVariant], env: str) -> tuple[TableVariant | None, float]:
    paper = PAPER_TABLE1[env]
    best, best_gap = None, math.inf
    for r in rows:
        if r.env != env or r.state_action is None or r.transition_action is None:
            continue
        gap = abs(r.state_action - paper[0]) + abs(r.transition_action - paper[1])
        if gap < best_gap:
            best, best_gap = r, gap
    return best, best_gap


#: What is known to differ between our setup and the paper's, per environment (facts about our
#: environments and experts, not measurements; the measurements are the variant rows).
SETUP_NOTES: dict[str, str] = {
    "CartPole-v1": "our expert is a PPO policy trained with RL Zoo's hyperparameters (return "
    "500); the paper's expert is not published",
    "MountainCar-v0": "our PPO expert reaches -107 (noisy -139); the paper's noisy expert -186, "
    "so its deterministic expert was likely weaker than ours",
    "Acrobot-v1": "our PPO expert; the paper's expert spins the outer joint several times per "
    "step (Sec. 6.2), ours may not",
    "LunarLander-v3": "LunarLander-v3's observation ends with two leg-contact flags (0/1) that "
    "toggle in about 0.4% of transitions and dominate raw transition distances; the paper's "
    "version (v2) and expert are unknown, and its Fig. 7 data came from a stochastic "
    "environment",
    PAPER_PONG: "the paper's Pong is most likely its authors' lab's two-player Wimblepong; "
    "ours is written from its rules (scripted opponent, 6-value state) with our own PPO expert",
    OUR_PONG: "our own two-player Pong, not the paper's: a paddle twice as tall, an opponent "
    "slower than the ball and a constant ball speed make ball tracking win 96% of points",
}


_EFFECT_NAMES = {
    "samples-50k": "all 50,000",
    "first-5k": "first 5,000",
    "standardized": "standardized",
    "noisy": "noisy expert",
    "stochastic": "stochastic env",
    "no-leg-flags": "no leg flags",
    "expert-seed-1": "PPO seed 1",
    "expert-seed-2": "PPO seed 2",
}


def _effects(base: TableVariant, rows: Sequence[TableVariant]) -> str:
    """How each measured change moves state-action / transition-action from the paper-setting
    row, and how much other random 5,000-subsets move it (sampling noise)."""
    by_id = {r.variant: r for r in rows}
    out = []
    for variant, name in _EFFECT_NAMES.items():
        r = by_id.get(variant)
        if (
            r is None
            or r.state_action is None
            or r.transition_action is None
            or base.state_action is None
            or base.transition_action is None
        ):
            continue
        d_sa = r.state_action - base.state_action
        d_ta = r.transition_action - base.transition_action
        out.append(f"{name} {d_sa:+.2f} / {d_ta:+.2f}")
    subsets = [r.transition_action for r in rows if r.variant.startswith("subset-")]
    if subsets and base.transition_action is not None:
        spread = max(abs(t - base.transition_action) for t in subsets if t is not None)
        out.append(f"other random 5,000 move transition-action by at most {spread:.2f}")
    return "effects on state-action / transition-action: " + ("; ".join(out) or "none measured")


def table_reasons(rows: Sequence[TableVariant]) -> dict[str, str]:
    """Per environment: how far our paper-setting row is from Table 1 and Table 2, which
    measured variant comes closest and whether any reaches the paper's values; then the setup
    note. Generated from the rows, so the text follows the measurements."""
    out: dict[str, str] = {}
    for env in TABLE_ENVS:
        mine = [r for r in rows if r.env == env]
        base = next((r for r in mine if r.variant == "paper"), None)
        if base is None:
            out[env] = "not measured yet"
            continue
        p_sa, p_ta = PAPER_TABLE1[env]
        parts = [
            f"paper setting: {_fmt(base.state_action)} / {_fmt(base.transition_action)} "
            f"(paper {p_sa} / {p_ta})"
        ]
        same = [
            r
            for r in mine
            if r.state_action is not None
            and r.transition_action is not None
            and abs(r.state_action - p_sa) <= TABLE1_TOLERANCE
            and abs(r.transition_action - p_ta) <= TABLE1_TOLERANCE
        ]
        best, _ = _closest(mine, env)
        if base in same:
            parts.append("Table 1 matches within 0.1")
        elif same:
            parts.append("Table 1 matches within 0.1 with: " + ", ".join(r.label for r in same[:3]))
        elif best is not None and best.variant != "paper":
            parts.append(
                f"closest: {best.label} ({_fmt(best.state_action)} / "
                f"{_fmt(best.transition_action)}); no measured variant reaches the paper's values"
            )
        else:
            parts.append("no measured variant comes closer than the paper setting")
        parts.append(_effects(base, mine))
        for expert in EXPERT_ORDER:
            want = PAPER_TABLE2.get((env, expert))
            full = next(
                (
                    r
                    for r in mine
                    if r.expert == expert and r.variant in ("samples-50k", "noisy-50k")
                ),
                None,
            )
            if want is None or full is None:
                continue
            hits = sorted({r.label for r in mine if r.expert == expert and r.chosen_k == want})
            k_text = f"Table 2 ({expert}): k = {full.chosen_k} on all {full.samples} (paper {want})"
            if full.chosen_k != want:
                k_text += (
                    "; k = " + str(want) + " with: " + ", ".join(hits[:3])
                    if hits
                    else "; no variant selects the paper's k"
                )
            parts.append(k_text)
        parts.append("setup: " + SETUP_NOTES.get(env, "-"))
        out[env] = "; ".join(parts)
    return out

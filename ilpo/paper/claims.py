"""The paper's claims (C1..C10) as data: what each says, the sweeps it needs, its verdict.

A claim is a typed, frozen record: the paper's statement, where it is made (section, figure,
table), the sweeps it needs (environment, methods, experts, |Z|) or the expert-data analysis
(Tables 1 and 2), and a verdict function. A verdict function turns the aggregates of
``ilpo.sweeps.runner.SweepSummary`` (and the table rows) into *checks*, each one sentence of what
was
compared and whether it held; ``combine`` makes the verdict from them:

- ``reproduced``: every check held; ``not reproduced``: none did; ``partly``: some did;
- ``not run``: a group or analysis the claim needs has no finished result yet.

Claims that need the same environment share one sweep (``env_sweeps``): its methods and
experts are the union of theirs, so C2 and C3 read the same MountainCar sweep. The protocols
(``PROTOCOLS``) say how many seeds and remaps, and which run budgets, a sweep gets.

``Reproduction`` is what ``experiments/reproduce.py`` writes (the JSON beside REPRODUCTION.md)
and what the service's Paper page reads: one model shared by the writer and its readers.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any, Literal, TypeVar

from pydantic import BaseModel, ConfigDict, Field

from ilpo.config import MODE_PRIOR_METHODS, ExpertKind, Method
from ilpo.paper.figures import Reference, band_chart, group_series
from ilpo.paper.tables import PAPER_TABLE1, PAPER_TABLE2, PIXEL_PONG
from ilpo.sweeps.runner import Band, ExpertSpec, GroupAggregate, Latents, SweepConfig, SweepSummary

REPRODUCTION_VERSION = 1
REPRODUCTION_JSON = Path(__file__).resolve().parents[1] / "assets" / "reproduction.json"
"""Where ``experiments/reproduce.py`` writes the data of REPRODUCTION.md: inside the package,
so that a fresh checkout and an installed service both show the Paper page."""
FIGURES = "experiments/results/figures"
"""Where REPRODUCTION.md's figures lie, relative to the report's directory."""
ProtocolT = TypeVar("ProtocolT")

Verdict = Literal["reproduced", "partly", "not reproduced", "not run"]
METHOD_ORDER: tuple[Method, ...] = ("ilpo", "ilpo-mp", "guided")
EXPERT_ORDER: tuple[ExpertKind, ...] = ("deterministic", "noisy")

ABOUT_RANDOM = 0.2
"""Normalized score at or below which a method counts as 'about random'."""
NEAR = 0.8
"""Fraction of a reference's margin over random that counts as 'near' / 'almost' it."""
TABLE1_TOLERANCE = 0.1
"""|ours - paper| of a Table 1 disparity that counts as the same value."""


class _Frozen(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


# ----------------------------------------------------------------------------- registry


class SweepNeed(_Frozen):
    """The groups a claim reads from its environment's sweep."""

    env: str
    methods: list[Method]
    experts: list[ExpertKind]
    latents: dict[Method, Latents] = {}


class Claim(_Frozen):
    id: str
    title: str
    statement: str
    """What the paper says (its words, shortened)."""
    where: str
    """Section, figure or table."""
    needs: list[SweepNeed] = []
    analysis: bool = False
    """Reads the expert-data analysis rows (Tables 1 and 2) instead of, or besides, sweeps."""


class Protocol(_Frozen):
    """Seeds, remaps and budgets of every sweep of one reproduction."""

    name: str
    description: str
    seeds: int
    remaps: int
    run: dict[str, Any] = {}
    """RunConfig overrides every member shares (empty: the paper's budgets, A.1)."""
    per_env: dict[str, dict[str, Any]] = {}
    """Further overrides per environment (merged over ``run``), and ``seeds`` per env."""
    prior_latents: Latents = "paper"
    """|Z| of the mode-prior methods (ILPO-MP, guided) where a claim names none: Table 2's,
    the |Z| the paper's experiments used, so that a claim is tested on the paper's setting
    (whether our selection finds the same k is claim C9's question)."""

    def seeds_of(self, env: str) -> int:
        return int(self.per_env.get(env, {}).get("seeds", self.seeds))

    def run_of(self, env: str) -> dict[str, Any]:
        extra = {k: v for k, v in self.per_env.get(env, {}).items() if k != "seeds"}
        return _merge(self.run, extra)


def _merge(base: dict[str, Any], extra: dict[str, Any]) -> dict[str, Any]:
    out = json.loads(json.dumps(base))
    for key, value in extra.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _merge(out[key], value)
        else:
            out[key] = value
    return out


_PONG_PRETRAIN = {"pretrain": {"epochs": 30}}  # A.1: 30 pre-training epochs for both Pongs

PROTOCOLS: dict[str, Protocol] = {
    "paper": Protocol(
        name="paper",
        description="the paper's (A.1): 12 seeds x 25 remaps, 50,000 transitions, 50 latent "
        "epochs, 20 pre-training epochs (30 for Pong), 1,000 remapping steps, |Z| of ILPO-MP "
        "and guided from Table 2",
        seeds=12,
        remaps=25,
        per_env={"ilpo/Pong-v0": _PONG_PRETRAIN, "ilpo/PongPixels-v0": _PONG_PRETRAIN},
    ),
    "quick": Protocol(
        name="quick",
        description="3 seeds x 5 remaps, 50,000 transitions, 10 latent epochs, 5 pre-training "
        "epochs, 1,000 remapping steps, |Z| of ILPO-MP and guided from Table 2; pixel Pong: 2 "
        "seeds, 10,000 transitions, 3 latent epochs",
        seeds=3,
        remaps=5,
        run={"latent": {"epochs": 10}, "pretrain": {"epochs": 5}},
        per_env={
            "ilpo/PongPixels-v0": {
                "seeds": 2,
                "dataset_size": 10_000,
                "latent": {"epochs": 3},
                "pretrain": {"epochs": 3},
            }
        },
    ),
    "smoke": Protocol(
        name="smoke",
        description="a pipeline check, no evidence: 2 seeds x 1 remap, 600 transitions, 2 latent "
        "epochs, 1 pre-training epoch, 100 remapping steps",
        seeds=2,
        remaps=1,
        run={
            "dataset_size": 600,
            "latent": {"epochs": 2},
            "pretrain": {"epochs": 1},
            "remap": {"steps": 100, "eval_every": 50, "final_episodes": 1},
            "log_every": 5,
        },
    ),
}


def _need(env: str, methods: Sequence[Method], experts: Sequence[ExpertKind]) -> SweepNeed:
    return SweepNeed(env=env, methods=list(methods), experts=list(experts))


_ALL_METHODS: list[Method] = list(METHOD_ORDER)
_BOTH: list[ExpertKind] = list(EXPERT_ORDER)

CLAIMS: tuple[Claim, ...] = (
    Claim(
        id="C1",
        title="CartPole: ILPO and ILPO-MP solve it",
        statement="ILPO is able to fully solve the task every single time with both "
        "deterministic and noisy expert demonstrations. No mode collapse occurs. ILPO-MP is "
        "able to reproduce the same behavior.",
        where="Sec. 5.1",
        needs=[_need("CartPole-v1", ["ilpo", "ilpo-mp"], _BOTH)],
    ),
    Claim(
        id="C2",
        title="MountainCar deterministic: ILPO collapses, ILPO-MP beats it",
        statement="With deterministic demonstrations ILPO's unique latent actions drop to 1 "
        "early and do not recover; its return equals a random policy's (-200). Pre-training "
        "(ILPO-MP) helps where ILPO failed.",
        where="Sec. 3.2, 5.1, Figs. 1, 5, 8",
        needs=[_need("MountainCar-v0", _ALL_METHODS, _BOTH)],
    ),
    Claim(
        id="C3",
        title="MountainCar noisy: ILPO-MP noisy performs best, above its expert",
        statement="ILPO-MP with noisy expert demonstrations performs best and vastly "
        "outperforms the expert it is trying to learn from (the noisy expert, -186).",
        where="Sec. 5.1, Figs. 1, 8",
        needs=[_need("MountainCar-v0", _ALL_METHODS, _BOTH)],
    ),
    Claim(
        id="C4",
        title="LunarLander: ILPO about random, ILPO-MP near the noisy expert",
        statement="Baseline ILPO does not outperform a random policy. ILPO-MP almost achieves "
        "the performance of the noisy expert when learning from deterministic expert actions.",
        where="Sec. 5.1, Fig. 5a",
        needs=[_need("LunarLander-v3", ["ilpo", "ilpo-mp"], _BOTH)],
    ),
    Claim(
        id="C5",
        title="Pong (vector): guided ILPO-MP improves further, ILPO-MP noisy equals the expert",
        statement="ILPO with deterministic demonstrations is close to a random policy. Guided "
        "ILPO-MP with deterministic demonstrations is another significant improvement over "
        "baseline ILPO and ILPO-MP; ILPO-MP with noisy demonstrations equals the deterministic "
        "expert.",
        where="Sec. 5.1, Fig. 5b",
        needs=[_need("ilpo/Pong-v0", _ALL_METHODS, _BOTH)],
    ),
    Claim(
        id="C6",
        title="Pong from pixels: ILPO-MP about ILPO, guidance needed",
        statement="Mode collapse still occurs; ILPO-MP performs on par with baseline ILPO. The "
        "guidance approach yields better results, for deterministic and noisy demonstrations.",
        where="Sec. 5.1, Fig. 5c",
        needs=[_need(PIXEL_PONG, _ALL_METHODS, _BOTH)],
    ),
    Claim(
        id="C7",
        title="Acrobot: ILPO good, ILPO-MP clearly worse, clustering fails",
        statement="ILPO solves Acrobot with ease; ILPO-MP achieves significantly lower task "
        "performance; the transitions-vs-clusters disparity stays close to one (clustering "
        "fails).",
        where="Sec. 6.2, 6.3, Fig. 6",
        needs=[_need("Acrobot-v1", ["ilpo", "ilpo-mp"], ["deterministic"])],
        analysis=True,
    ),
    Claim(
        id="C8",
        title="Table 1: transitions reflect the expert's actions, states do not",
        statement="The transition-action Procrustes disparities are significantly lower than "
        "the state-action ones in all environments except Acrobot (5,000 states).",
        where="Sec. 4.2, Table 1",
        analysis=True,
    ),
    Claim(
        id="C9",
        title="Table 2: the number of latent actions ILPO-MP selects",
        statement="The selected numbers of latent actions: Acrobot 19, CartPole 2, MountainCar "
        "5 (noisy 3), LunarLander 12, Pong 6 (noisy 8).",
        where="Sec. 6.3, A.1, Table 2, Fig. 7",
        analysis=True,
    ),
    Claim(
        id="C10",
        title="Stochastic environments do not change the collapse",
        statement="In the stochastic MountainCar the deterministic expert's data exhibits the "
        "same collapsed state: ILPO's performance and latent action diversity as in the "
        "deterministic environment.",
        where="Sec. 6.5, Fig. 9",
        needs=[_need("ilpo/MountainCarStochastic-v0", ["ilpo"], ["deterministic"])],
    ),
)

CLAIM_IDS = tuple(c.id for c in CLAIMS)

TABLE_ENVS: tuple[str, ...] = tuple(PAPER_TABLE1)


def get_claims(ids: Sequence[str] | None = None) -> list[Claim]:
    """The claims with these ids (all when None), in registry order; unknown ids raise."""
    if not ids:
        return list(CLAIMS)
    unknown = [i for i in ids if i.upper() not in CLAIM_IDS]
    if unknown:
        raise ValueError(
            f"unknown claim {', '.join(unknown)}; the claims are {', '.join(CLAIM_IDS)}"
        )
    wanted = {i.upper() for i in ids}
    return [c for c in CLAIMS if c.id in wanted]


def sweep_envs(claims: Sequence[Claim] = CLAIMS) -> list[str]:
    """Environments the claims need a sweep of, in registry order."""
    out: list[str] = []
    for claim in claims:
        for need in claim.needs:
            if need.env not in out:
                out.append(need.env)
    return out


def env_sweep(env: str, protocol: Protocol) -> SweepConfig:
    """The one sweep of ``env`` under ``protocol``: the union of what *every* claim of the
    registry needs there (not only the selected ones), so that the sweep's config, and with it
    its directory and resume rule, is the same whichever claims are asked for."""
    needs = [n for c in CLAIMS for n in c.needs if n.env == env]
    if not needs:
        raise ValueError(f"no claim needs a sweep of {env}")
    methods = [m for m in METHOD_ORDER if any(m in n.methods for n in needs)]
    experts = [e for e in EXPERT_ORDER if any(e in n.experts for n in needs)]
    latents: dict[Method, Latents] = {}
    for n in needs:
        for method, z in n.latents.items():
            if latents.get(method, z) != z:
                raise ValueError(f"claims disagree on |Z| of {method} in {env}")
            latents[method] = z
    for method in methods:
        if method in MODE_PRIOR_METHODS:
            latents.setdefault(method, protocol.prior_latents)
    return SweepConfig(
        env=env,
        methods=methods,
        experts=[ExpertSpec(kind=e) for e in experts],
        seeds=protocol.seeds_of(env),
        remaps=protocol.remaps,
        latents=latents,  # type: ignore[arg-type]
        run=protocol.run_of(env),
    )


def env_sweeps(protocol: Protocol, claims: Sequence[Claim] = CLAIMS) -> dict[str, SweepConfig]:
    return {env: env_sweep(env, protocol) for env in sweep_envs(claims)}


# ----------------------------------------------------------------------------- table rows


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
    "ilpo/Pong-v0": "our two-player Pong is a re-implementation of the paper's custom "
    "environment (scripted opponent, 6-value state), with our own PPO expert",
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
        if r is None or None in (r.state_action, r.transition_action, base.state_action,
                                 base.transition_action):  # fmt: skip
            continue
        d_sa = r.state_action - base.state_action  # type: ignore[operator]
        d_ta = r.transition_action - base.transition_action  # type: ignore[operator]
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


# ----------------------------------------------------------------------------- evidence


class Check(_Frozen):
    """One comparison a verdict rests on."""

    text: str
    passed: bool | None
    """None: the data it needs is missing (the claim is then 'not run')."""


class GroupNumbers(_Frozen):
    """A (method, expert) group of a sweep as the report shows it."""

    env: str
    group: str
    method: str
    expert: str
    finished: int
    seeds: int
    mean: float | None = None
    std: float | None = None
    ci95: tuple[float, float] | None = None
    normalized_score: float | None = None
    seeds_collapsed: int = 0
    expert_return: float | None = None
    random_return: float | None = None

    @classmethod
    def of(cls, env: str, g: GroupAggregate) -> GroupNumbers:
        f = g.final_return
        return cls(
            env=env,
            group=g.group,
            method=g.method,
            expert=g.expert,
            finished=g.finished,
            seeds=g.seeds,
            mean=None if f is None else f.mean,
            std=None if f is None else f.std,
            ci95=None if f is None else f.ci95,
            normalized_score=g.normalized_score,
            seeds_collapsed=g.seeds_collapsed,
            expert_return=g.expert_return,
            random_return=g.random_return,
        )


class SweepRef(_Frozen):
    """A sweep a reproduction read: where it lies, its config, its figure data."""

    key: str
    """Its directory name under the results root (``<protocol>-<env>``)."""
    env: str
    protocol: str
    path: str
    """Relative to the repository root."""
    config: SweepConfig
    finished: int
    members: int
    groups: list[GroupNumbers] = []
    return_curves: dict[str, Band] = {}
    """Mean +- std of the return against remapping steps, per group (Figs. 1a, 5)."""
    unique_latents: dict[str, Band] = {}
    """Mean +- std of unique latent actions per batch, per group (Fig. 1b)."""
    group_seconds: dict[str, float] = {}
    """Wall seconds each finished group took (its members train together)."""


class ClaimResult(_Frozen):
    id: str
    title: str
    statement: str
    where: str
    verdict: Verdict
    reason: str
    """One line: what was checked (what failed, where it differs)."""
    protocol: str | None = None
    sweeps: list[str] = []
    """Keys of the SweepRefs it read."""
    numbers: list[GroupNumbers] = []
    checks: list[Check] = []


class Reproduction(_Frozen):
    """REPRODUCTION.md as data: the verdicts, the sweeps and the table rows behind them."""

    version: int = REPRODUCTION_VERSION
    command: str
    protocols: dict[str, str]
    """Protocol name -> description, for the protocols any claim used."""
    claims: list[ClaimResult]
    sweeps: list[SweepRef] = []
    tables: list[TableVariant] = []
    table_reasons: dict[str, str] = {}
    paper_table1: dict[str, tuple[float, float]] = Field(default_factory=lambda: dict(PAPER_TABLE1))
    paper_table2: list[tuple[str, str, int]] = Field(
        default_factory=lambda: [(e, x, k) for (e, x), k in PAPER_TABLE2.items()]
    )


def read_reproduction(path: Path = REPRODUCTION_JSON) -> Reproduction:
    return Reproduction.model_validate_json(Path(path).read_text())


# ----------------------------------------------------------------------------- checks


class Evidence:
    """What the verdict functions read: the sweeps by environment and the table rows."""

    def __init__(
        self, sweeps: Mapping[str, SweepSummary], tables: Sequence[TableVariant] = ()
    ) -> None:
        self.sweeps = dict(sweeps)
        self.tables = list(tables)

    def group(self, env: str, method: str, expert: str) -> GroupAggregate | None:
        summary = self.sweeps.get(env)
        if summary is None:
            return None
        return next(
            (g for g in summary.groups if g.method == method and g.expert_kind == expert), None
        )

    def groups(self, env: str) -> list[GroupAggregate]:
        summary = self.sweeps.get(env)
        return [] if summary is None else list(summary.groups)

    def row(self, env: str, variant: str = "paper") -> TableVariant | None:
        return next((r for r in self.tables if r.env == env and r.variant == variant), None)


def _fmt(value: float | None, digits: int = 2) -> str:
    if value is None or not math.isfinite(value):
        return "-"
    if abs(value) < 0.01 and value != 0:
        return f"{value:.3f}"
    return f"{value:.{digits}f}"


METHOD_NAMES = {"ilpo": "ILPO", "ilpo-mp": "ILPO-MP", "guided": "guided ILPO-MP"}


def method_label(method: str, expert: str) -> str:
    """'ILPO-MP noisy': how checks, tables and figures name a group."""
    return f"{METHOD_NAMES.get(method, method)} {expert}"


def _name(g: GroupAggregate) -> str:
    return method_label(g.method, g.expert)


def _ready(g: GroupAggregate | None) -> bool:
    return g is not None and g.finished > 0 and g.final_return is not None


def _missing(what: str, why: str = "no finished seed yet") -> Check:
    return Check(text=f"{what}: {why}", passed=None)


def about_random(g: GroupAggregate | None, what: str) -> Check:
    if not _ready(g):
        return _missing(what)
    assert g is not None and g.final_return is not None
    ok = g.normalized_score is not None and g.normalized_score <= ABOUT_RANDOM
    return Check(
        text=f"{_name(g)} about random: normalized {_fmt(g.normalized_score)} "
        f"({'<=' if ok else '>'} {ABOUT_RANDOM}), return {_fmt(g.final_return.mean, 1)} vs "
        f"random {_fmt(g.random_return, 1)}",
        passed=ok,
    )


def mostly_collapsed(g: GroupAggregate | None, what: str) -> Check:
    if not _ready(g):
        return _missing(what)
    assert g is not None
    ok = g.seeds_collapsed * 2 > g.finished
    return Check(
        text=f"{_name(g)} collapsed in most seeds: {g.seeds_collapsed} of {g.finished}",
        passed=ok,
    )


def none_collapsed(g: GroupAggregate | None, what: str) -> Check:
    if not _ready(g):
        return _missing(what)
    assert g is not None
    return Check(
        text=f"{_name(g)} never collapsed: {g.seeds_collapsed} of {g.finished} seeds collapsed",
        passed=g.seeds_collapsed == 0,
    )


def better(a: GroupAggregate | None, b: GroupAggregate | None, what: str) -> Check:
    """a above b with non-overlapping 95% intervals (means only where a group has one seed)."""
    if not _ready(a) or not _ready(b):
        return _missing(what)
    assert a is not None and b is not None and a.final_return and b.final_return
    fa, fb = a.final_return, b.final_return
    if fa.ci95 is not None and fb.ci95 is not None:
        ok = fa.ci95[0] > fb.ci95[1]
        how = (
            "95% intervals separate"
            if ok
            else ("higher, but the 95% intervals overlap" if fa.mean > fb.mean else "not higher")
        )
        text = (
            f"{_name(a)} above {_name(b)}: {_fmt(fa.mean, 1)} [{_fmt(fa.ci95[0], 1)}, "
            f"{_fmt(fa.ci95[1], 1)}] vs {_fmt(fb.mean, 1)} [{_fmt(fb.ci95[0], 1)}, "
            f"{_fmt(fb.ci95[1], 1)}]: {how}"
        )
    else:
        ok = fa.mean > fb.mean
        text = f"{_name(a)} above {_name(b)}: {_fmt(fa.mean, 1)} vs {_fmt(fb.mean, 1)} (one seed)"
    return Check(text=text, passed=ok)


def similar(a: GroupAggregate | None, b: GroupAggregate | None, what: str) -> Check:
    """a on par with b: their 95% intervals overlap."""
    if not _ready(a) or not _ready(b):
        return _missing(what)
    assert a is not None and b is not None and a.final_return and b.final_return
    fa, fb = a.final_return, b.final_return
    if fa.ci95 is None or fb.ci95 is None:
        return Check(text=f"{_name(a)} on par with {_name(b)}: one seed, cannot tell", passed=None)
    ok = fa.ci95[0] <= fb.ci95[1] and fb.ci95[0] <= fa.ci95[1]
    return Check(
        text=f"{_name(a)} on par with {_name(b)}: {_fmt(fa.mean, 1)} vs {_fmt(fb.mean, 1)}, "
        f"95% intervals {'overlap' if ok else 'separate'}",
        passed=ok,
    )


def solved(
    summary: SweepSummary | None, g: GroupAggregate | None, threshold: float, what: str
) -> Check:
    """Every finished seed's final return at or above ``threshold``."""
    if summary is None or not _ready(g):
        return _missing(what)
    assert g is not None
    done = [
        m
        for m in summary.members
        if m.group == g.group and m.status == "succeeded" and m.final_return is not None
    ]
    hits = sum(1 for m in done if (m.final_return or 0) >= threshold)
    return Check(
        text=f"{_name(g)} solves it every time: {hits} of {len(done)} seeds at >= {threshold:g}",
        passed=hits == len(done) and done != [],
    )


def near(
    g: GroupAggregate | None, target: float | None, random: float | None, label: str, what: str
) -> Check:
    """g's mean reaches NEAR of the target's margin over random (target - random)."""
    if not _ready(g) or target is None or random is None:
        return _missing(what)
    assert g is not None and g.final_return is not None
    margin = target - random
    score = (g.final_return.mean - random) / margin if margin else None
    ok = score is not None and score >= NEAR
    return Check(
        text=f"{_name(g)} near {label}: {_fmt(g.final_return.mean, 1)} vs {_fmt(target, 1)} "
        f"({_fmt(score)} of its margin over random, need {NEAR})",
        passed=ok,
    )


def best_of(g: GroupAggregate | None, groups: Sequence[GroupAggregate], what: str) -> Check:
    if not _ready(g) or any(not _ready(o) for o in groups):
        return _missing(what)
    assert g is not None and g.final_return is not None
    top = max(groups, key=lambda o: o.final_return.mean if o.final_return else -math.inf)
    ok = top.group == g.group
    return Check(
        text=f"{_name(g)} best of {len(groups)} groups: {_fmt(g.final_return.mean, 1)}"
        + ("" if ok else f"; best is {_name(top)} at {_fmt(top.final_return.mean, 1)}"),  # type: ignore[union-attr]
        passed=ok,
    )


def above(g: GroupAggregate | None, reference: float | None, label: str, what: str) -> Check:
    if not _ready(g) or reference is None:
        return _missing(what)
    assert g is not None and g.final_return is not None
    ok = g.final_return.mean > reference
    return Check(
        text=f"{_name(g)} above {label}: {_fmt(g.final_return.mean, 1)} vs {_fmt(reference, 1)}",
        passed=ok,
    )


def combine(checks: Sequence[Check]) -> tuple[Verdict, str]:
    """The verdict and its one-line reason: the failed checks (all of them when reproduced)."""
    if not checks:
        return "not run", "nothing to check"
    missing = [c for c in checks if c.passed is None]
    if missing:
        done = [c for c in checks if c.passed is not None]
        reason = "missing: " + "; ".join(dict.fromkeys(c.text for c in missing))
        if done:  # what the partial results already show
            reason += "; so far: " + "; ".join(
                f"{'held' if c.passed else 'failed'}: {c.text}" for c in done
            )
        return "not run", reason
    passed = [c for c in checks if c.passed]
    failed = [c for c in checks if not c.passed]
    if not failed:
        return "reproduced", "; ".join(c.text for c in checks)
    verdict: Verdict = "partly" if passed else "not reproduced"
    return verdict, "; ".join(c.text for c in failed)


# ----------------------------------------------------------------------------- verdicts

VerdictFn = Callable[[Evidence], list[Check]]


def _c1(ev: Evidence) -> list[Check]:
    env = "CartPole-v1"
    summary = ev.sweeps.get(env)
    checks = []
    for method in ("ilpo", "ilpo-mp"):
        for expert in EXPERT_ORDER:
            g = ev.group(env, method, expert)
            checks.append(solved(summary, g, 475.0, f"{method} {expert}"))
    for expert in EXPERT_ORDER:
        checks.append(none_collapsed(ev.group(env, "ilpo", expert), f"ilpo {expert} (collapse)"))
    return checks


def _c2(ev: Evidence) -> list[Check]:
    env = "MountainCar-v0"
    ilpo, mp = ev.group(env, "ilpo", "deterministic"), ev.group(env, "ilpo-mp", "deterministic")
    return [
        about_random(ilpo, "ilpo deterministic"),
        mostly_collapsed(ilpo, "ilpo deterministic"),
        better(mp, ilpo, "ilpo-mp vs ilpo, deterministic"),
    ]


def _c3(ev: Evidence) -> list[Check]:
    env = "MountainCar-v0"
    g = ev.group(env, "ilpo-mp", "noisy")
    return [
        best_of(g, ev.groups(env), "ilpo-mp noisy vs every group"),
        above(g, None if g is None else g.expert_return, "its noisy expert", "ilpo-mp noisy"),
    ]


def _c4(ev: Evidence) -> list[Check]:
    env = "LunarLander-v3"
    ilpo, mp = ev.group(env, "ilpo", "deterministic"), ev.group(env, "ilpo-mp", "deterministic")
    noisy = ev.group(env, "ilpo", "noisy") or ev.group(env, "ilpo-mp", "noisy")
    target = None if noisy is None else noisy.expert_return
    random = None if mp is None else mp.random_return
    return [
        about_random(ilpo, "ilpo deterministic"),
        near(mp, target, random, "the noisy expert", "ilpo-mp deterministic"),
    ]


def _c5(ev: Evidence) -> list[Check]:
    env = "ilpo/Pong-v0"
    ilpo = ev.group(env, "ilpo", "deterministic")
    mp = ev.group(env, "ilpo-mp", "deterministic")
    guided = ev.group(env, "guided", "deterministic")
    mp_noisy = ev.group(env, "ilpo-mp", "noisy")
    det_expert = None if ilpo is None else ilpo.expert_return
    random = None if mp_noisy is None else mp_noisy.random_return
    return [
        about_random(ilpo, "ilpo deterministic"),
        better(guided, ilpo, "guided vs ilpo, deterministic"),
        better(guided, mp, "guided vs ilpo-mp, deterministic"),
        near(mp_noisy, det_expert, random, "the deterministic expert", "ilpo-mp noisy"),
    ]


def _c6(ev: Evidence) -> list[Check]:
    env = PIXEL_PONG
    ilpo, mp = ev.group(env, "ilpo", "deterministic"), ev.group(env, "ilpo-mp", "deterministic")
    return [
        similar(mp, ilpo, "ilpo-mp vs ilpo, deterministic"),
        better(ev.group(env, "guided", "deterministic"), mp, "guided vs ilpo-mp, deterministic"),
        better(
            ev.group(env, "guided", "noisy"),
            ev.group(env, "ilpo-mp", "noisy"),
            "guided vs ilpo-mp, noisy",
        ),
    ]


def _c7(ev: Evidence) -> list[Check]:
    env = "Acrobot-v1"
    ilpo, mp = ev.group(env, "ilpo", "deterministic"), ev.group(env, "ilpo-mp", "deterministic")
    checks = []
    if not _ready(ilpo):
        checks.append(_missing("ilpo deterministic"))
    else:
        assert ilpo is not None
        score = ilpo.normalized_score
        checks.append(
            Check(
                text=f"ILPO deterministic good: normalized {_fmt(score)} (need {NEAR})",
                passed=score is not None and score >= NEAR,
            )
        )
    checks.append(better(ilpo, mp, "ilpo vs ilpo-mp, deterministic"))
    row = ev.row(env, "samples-50k") or ev.row(env)
    if row is None:
        checks.append(_missing("Acrobot analysis", "no analysis row yet"))
    else:
        checks.append(
            Check(
                text=f"clustering fails on Acrobot: min transitions-vs-clusters "
                f"{_fmt(row.min_transitions_vs_clusters)} over k = 2..20 "
                f"({'not ' if not row.clusterable else ''}clusterable; {row.samples} samples)",
                passed=not row.clusterable,
            )
        )
    return checks


def _c8(ev: Evidence) -> list[Check]:
    checks = []
    for env, (p_sa, p_ta) in PAPER_TABLE1.items():
        row = ev.row(env)
        if row is None or row.state_action is None or row.transition_action is None:
            checks.append(_missing(f"Table 1 {env}", "no analysis row yet"))
            continue
        sa, ta = row.state_action, row.transition_action
        if env == "Acrobot-v1":  # the paper's exception: transitions do not reflect actions
            shape_ok, shape = ta >= 0.9, "transition-action stays high (>= 0.9)"
        else:
            shape_ok, shape = ta < sa, "transition-action below state-action"
        close = abs(sa - p_sa) <= TABLE1_TOLERANCE and abs(ta - p_ta) <= TABLE1_TOLERANCE
        checks.append(Check(text=f"{env}: {shape} ({_fmt(sa)} / {_fmt(ta)})", passed=shape_ok))
        checks.append(
            Check(
                text=f"{env}: {_fmt(sa)} / {_fmt(ta)} vs paper {p_sa} / {p_ta}: "
                f"{'within' if close else 'not within'} {TABLE1_TOLERANCE}",
                passed=close,
            )
        )
    return checks


def _c9(ev: Evidence) -> list[Check]:
    checks = []
    for (env, expert), want in PAPER_TABLE2.items():
        full = "samples-50k" if expert == "deterministic" else "noisy-50k"
        row = ev.row(env, full) or ev.row(env, "paper" if expert == "deterministic" else "noisy")
        if row is None:
            checks.append(_missing(f"Table 2 {env} {expert}", "no analysis row yet"))
            continue
        checks.append(
            Check(
                text=f"{env} {expert}: k = {row.chosen_k} (paper {want}; {row.samples} samples)",
                passed=row.chosen_k == want,
            )
        )
    return checks


def _c10(ev: Evidence) -> list[Check]:
    g = ev.group("ilpo/MountainCarStochastic-v0", "ilpo", "deterministic")
    return [about_random(g, "ilpo deterministic"), mostly_collapsed(g, "ilpo deterministic")]


VERDICTS: dict[str, VerdictFn] = {
    "C1": _c1,
    "C2": _c2,
    "C3": _c3,
    "C4": _c4,
    "C5": _c5,
    "C6": _c6,
    "C7": _c7,
    "C8": _c8,
    "C9": _c9,
    "C10": _c10,
}


def judge(
    claim: Claim,
    evidence: Evidence,
    protocol: str | None = None,
    sweep_keys: Sequence[str] = (),
) -> ClaimResult:
    """The claim's verdict on this evidence, with the numbers of the groups it read."""
    checks = VERDICTS[claim.id](evidence)
    verdict, reason = combine(checks)
    numbers = []
    for need in claim.needs:
        for g in evidence.groups(need.env):
            if g.method in need.methods and g.expert_kind in need.experts:
                numbers.append(GroupNumbers.of(need.env, g))
    incomplete = [n for n in numbers if 0 < n.finished < n.seeds]
    if incomplete and verdict != "not run":
        reason += (
            " (incomplete: "
            + ", ".join(f"{n.group} {n.finished}/{n.seeds} seeds" for n in incomplete)
            + ")"
        )
    return ClaimResult(
        id=claim.id,
        title=claim.title,
        statement=claim.statement,
        where=claim.where,
        verdict=verdict,
        reason=reason,
        protocol=protocol,
        sweeps=list(sweep_keys),
        numbers=numbers,
        checks=checks,
    )


def choose_result(
    judged: Sequence[tuple[ProtocolT, ClaimResult]],
) -> tuple[ProtocolT, ClaimResult] | None:
    """The verdict to report from one claim's verdicts under each protocol, best first.

    The first decided one (not 'not run'): a better protocol still unfinished must not hide a
    verdict a later one decided; its sweeps are listed with the chosen result, as unfinished.
    With none decided, the best protocol's (its 'not run' says what held so far).
    """
    if not judged:
        return None
    pick = next((i for i, (_, r) in enumerate(judged) if r.verdict != "not run"), 0)
    protocol, result = judged[pick]
    unfinished = [k for _, r in judged[:pick] for k in r.sweeps]
    return protocol, result.model_copy(update={"sweeps": [*result.sweeps, *unfinished]})


# ----------------------------------------------------------------------------- markdown


def _ret(n: GroupNumbers) -> str:
    if n.mean is None:
        return "–"
    return f"{n.mean:.1f} ± {n.std or 0:.1f}"


def _figure_names(key: str) -> tuple[str, str]:
    return f"{FIGURES}/{key}-return.svg", f"{FIGURES}/{key}-unique-latents.svg"


def render_figures(rep: Reproduction) -> dict[str, str]:
    """Each sweep's two figures (path relative to the report -> SVG): the mean +- std return
    against remapping steps with the expert and random references (Figs. 1a, 5, 8), and the
    unique latent actions per batch against latent steps (Fig. 1b)."""
    out: dict[str, str] = {}
    for s in rep.sweeps:
        rows = [(n.group, n.method, n.expert, method_label(n.method, n.expert)) for n in s.groups]
        refs: dict[str, float] = {}
        for n in s.groups:
            if n.expert_return is not None:
                refs.setdefault(f"{n.expert} expert", n.expert_return)
        random = next((n.random_return for n in s.groups if n.random_return is not None), None)
        if random is not None:
            refs["random"] = random
        returns, unique = _figure_names(s.key)
        where = f"{s.env}, {s.protocol} protocol"
        out[returns] = band_chart(
            f"Return during remapping: {where}",
            "remapping environment steps",
            "greedy return",
            group_series(rows, s.return_curves),
            [Reference(label, value) for label, value in refs.items()],
        )
        out[unique] = band_chart(
            f"Unique latent actions per batch: {where}",
            "latent learning step",
            "unique latent actions",
            group_series(rows, s.unique_latents),
        )
    return out


def render_markdown(rep: Reproduction) -> str:
    """REPRODUCTION.md from the data (the only way it is written)."""
    sweeps = {s.key: s for s in rep.sweeps}
    out = [
        "# Reproducing ILPO-MP: every claim, beside the paper",
        "",
        f"Generated by `{rep.command}` from the results in `experiments/results/`; do not edit "
        "by hand (the data is in `ilpo/assets/reproduction.json`, which the dashboard's Paper "
        "page shows). Verdicts: *reproduced* (every check held), *partly*, *not reproduced* "
        "(none held), *not run* (results missing).",
        "",
        "Protocols used:",
        "",
    ]
    for name, text in rep.protocols.items():
        out.append(f"- **{name}**: {text}")
    out += [
        "",
        "| claim | paper | where | verdict | protocol | what was checked |",
        "|---|---|---|---|---|---|",
    ]
    for c in rep.claims:
        out.append(
            f"| {c.id} | {c.title} | {c.where} | **{c.verdict}** | {c.protocol or '–'} "
            f"| {c.reason.replace('|', '/')} |"
        )
    for c in rep.claims:
        out += ["", f"## {c.id}: {c.title} ({c.where})", "", f"> {c.statement}", ""]
        out.append(
            f"**Verdict: {c.verdict}**" + (f" (protocol: {c.protocol})" if c.protocol else "")
        )
        out.append("")
        for key in c.sweeps:
            s = sweeps.get(key)
            if s is not None:
                took = sum(s.group_seconds.values())
                unfinished = (
                    f" ({s.protocol} protocol, unfinished: not judged yet)"
                    if s.protocol != c.protocol
                    else ""
                )
                if out[-1]:  # a paragraph of its own after the previous sweep's figures
                    out.append("")
                out.append(
                    f"Sweep `{s.path}`{unfinished}: {s.finished} of {s.members} members finished"
                    + (
                        f"; its finished groups took {took / 3600:.2f} h of worker time ("
                        + ", ".join(f"{k} {v / 60:.0f} min" for k, v in s.group_seconds.items())
                        + ")."
                        if s.group_seconds
                        else "."
                    )
                )
                returns, unique = _figure_names(s.key)
                out += [
                    "",
                    f"![Return during remapping, {s.env}]({returns}) "
                    f"![Unique latent actions per batch, {s.env}]({unique})",
                ]
        if c.numbers:
            out += [
                "",
                "| env | method | expert | seeds done | final return (mean ± std) | 95% interval "
                "| normalized | seeds collapsed | expert / random |",
                "|---|---|---|---|---|---|---|---|---|",
            ]
            for n in c.numbers:
                ci = "–" if n.ci95 is None else f"{n.ci95[0]:.1f} .. {n.ci95[1]:.1f}"
                refs = f"{_fmt(n.expert_return, 1)} / {_fmt(n.random_return, 1)}"
                out.append(
                    f"| {n.env} | {n.method} | {n.expert} | {n.finished}/{n.seeds} | {_ret(n)} "
                    f"| {ci} | {_fmt(n.normalized_score)} | {n.seeds_collapsed} of {n.finished} "
                    f"| {refs} |"
                )
        out += ["", "Checks:", ""]
        for ch in c.checks:
            mark = {True: "held", False: "failed", None: "not run"}[ch.passed]
            out.append(f"- {mark}: {ch.text}")
    out += _tables_markdown(rep)
    return "\n".join(out) + "\n"


def _tables_markdown(rep: Reproduction) -> list[str]:
    out = ["", "## Table 1 and Table 2: what else could explain the differences", ""]
    if not rep.tables:
        return [*out, "No analysis rows yet (`experiments/table_variants.py`)."]
    out += [
        "Each row is the analysis of `ilpo analyze` under one setting; *paper* is the paper's "
        "(deterministic expert, raw states, a random 5,000 of 50,000 transitions).",
        "",
        "| env | variant | state-action | transition-action | paper Table 1 | k | paper Table 2 "
        "| min trans-clusters | expert return |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rep.tables:
        p1 = PAPER_TABLE1.get(r.env)
        p2 = PAPER_TABLE2.get((r.env, r.expert))
        out.append(
            f"| {r.env} | {r.label} | {_fmt(r.state_action, 3)} | {_fmt(r.transition_action, 3)} "
            f"| {'–' if p1 is None or r.expert != 'deterministic' else f'{p1[0]} / {p1[1]}'} "
            f"| {r.chosen_k} | {'–' if p2 is None else p2} | {_fmt(r.min_transitions_vs_clusters)} "
            f"| {_fmt(r.expert_return, 1)} |"
        )
    out += ["", "Why they differ, per environment:", ""]
    for env, text in rep.table_reasons.items():
        out.append(f"- **{env}**: {text}")
    return out

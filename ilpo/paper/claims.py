"""The paper's claims (C1..C10) as data: what each says, the sweeps it needs, its verdict.

This module owns the registry (``Claim``, ``CLAIMS``, the ``PROTOCOLS``, the sweep each
environment gets) and the verdicts (``Evidence``, one verdict function per claim, ``judge``,
``choose_result``). The checks the verdicts rest on are ``ilpo.paper.checks``, the table
variants ``ilpo.paper.variants``, the report's data and Markdown ``ilpo.paper.report``; their
names are re-exported here, where they were before the split.

A claim is a typed, frozen record: the paper's statement, where it is made (section, figure,
table), the sweeps it needs (environment, methods, experts, |Z|) or the expert-data analysis
(Tables 1 and 2), and a verdict function. A verdict function turns the aggregates of
``ilpo.sweeps.runner.SweepSummary`` (and the table rows) into *checks*, each one sentence of what
was compared and whether it held; ``combine`` makes the verdict from them:

- ``reproduced``: every check held; ``not reproduced``: none did; ``partly``: some did;
- ``not run``: a group or analysis the claim needs has no finished result yet.

Claims that need the same environment share one sweep (``env_sweeps``): its methods and
experts are the union of theirs, so C2 and C3 read the same MountainCar sweep. The protocols
(``PROTOCOLS``) say how many seeds and remaps, and which run budgets, a sweep gets.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping, Sequence
from typing import Any, TypeVar

from ilpo.config import MODE_PRIOR_METHODS, ExpertKind, Method
from ilpo.paper.checks import (  # noqa: F401  (re-exported: the claims' names before the split)
    ABOUT_RANDOM,
    EQUIVALENCE_MARGIN,
    EXPERT_ORDER,
    METHOD_NAMES,
    METHOD_ORDER,
    NEAR,
    Check,
    Verdict,
    _fmt,
    _Frozen,
    _missing,
    _name,
    _ready,
    about_random,
    above,
    best_of,
    better,
    combine,
    good,
    holm_checks,
    method_label,
    mostly_collapsed,
    near,
    none_collapsed,
    similar,
    solved,
)
from ilpo.paper.report import (  # noqa: F401
    FIGURES,
    REPRODUCTION_JSON,
    REPRODUCTION_VERSION,
    ClaimResult,
    GroupNumbers,
    Reproduction,
    SweepRef,
    read_reproduction,
    render_figures,
    render_markdown,
)
from ilpo.paper.tables import PAPER_PONG, PAPER_TABLE1, PAPER_TABLE2, PIXEL_PONG
from ilpo.paper.variants import (  # noqa: F401
    SETUP_NOTES,
    TABLE1_TOLERANCE,
    TABLE_ENVS,
    TableVariant,
    table_reasons,
)
from ilpo.sweeps.runner import ExpertSpec, GroupAggregate, Latents, SweepConfig, SweepSummary

ProtocolT = TypeVar("ProtocolT")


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
        per_env={PAPER_PONG: _PONG_PRETRAIN, PIXEL_PONG: _PONG_PRETRAIN},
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
            PIXEL_PONG: {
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
        needs=[_need(PAPER_PONG, _ALL_METHODS, _BOTH)],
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
    latents: dict[Method, Latents | list[Latents]] = {}  # SweepConfig.latents' type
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
        latents=latents,
        run=protocol.run_of(env),
    )


def env_slug(env: str) -> str:
    """How a sweep directory names ``env``: 'ilpo/Wimblepong-v0' -> 'wimblepong-v0'."""
    return env.split("/")[-1].lower()


def env_sweeps(protocol: Protocol, claims: Sequence[Claim] = CLAIMS) -> dict[str, SweepConfig]:
    return {env: env_sweep(env, protocol) for env in sweep_envs(claims)}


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
    env = PAPER_PONG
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
    checks = [good(ilpo, "ilpo deterministic")]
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
    checks = holm_checks(VERDICTS[claim.id](evidence))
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
        detectable=[c.detectable for c in checks if c.detectable],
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

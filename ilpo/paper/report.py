"""REPRODUCTION.md as data (``Reproduction``) and as Markdown and figures.

``Reproduction`` is what ``experiments/reproduce.py`` writes (the JSON beside REPRODUCTION.md)
and what the service's Paper page reads: one model shared by the writer and its readers.
``render_markdown`` and ``render_figures`` are the only way the report and its figures are
written.
"""

from __future__ import annotations

from pathlib import Path

from pydantic import Field

from ilpo.paper.ablation import Ablation, render_ablation
from ilpo.paper.checks import Check, Verdict, _fmt, _Frozen, method_label
from ilpo.paper.figures import Reference, band_chart, group_series
from ilpo.paper.tables import PAPER_TABLE1, PAPER_TABLE2
from ilpo.paper.variants import TableVariant
from ilpo.paths import REPRODUCTION_JSON
from ilpo.sweeps.runner import Band, GroupAggregate, SweepConfig

REPRODUCTION_VERSION = 1
"""Where ``experiments/reproduce.py`` writes the data of REPRODUCTION.md: inside the package,
so that a fresh checkout and an installed service both show the Paper page."""
FIGURES = "experiments/results/figures"
"""Where REPRODUCTION.md's figures lie, relative to the report's directory."""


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
    iqm: float | None = None
    """Interquartile mean of the seeds' final returns (``ilpo.stats``)."""
    iqm_ci95: tuple[float, float] | None = None
    """Its 95% stratified bootstrap interval."""
    normalized_iqm: float | None = None
    normalized_iqm_ci95: tuple[float, float] | None = None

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
            iqm=None if g.returns is None else g.returns.iqm.value,
            iqm_ci95=None if g.returns is None else g.returns.iqm.ci95,
            normalized_iqm=None if g.scores is None else g.scores.iqm.value,
            normalized_iqm_ci95=None if g.scores is None else g.scores.iqm.ci95,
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
    detectable: list[str] = []
    """Per statistical check, the smallest difference its seeds could detect (two-sided
    alpha 0.05, 80% power), in the check's units."""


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
    ablation: Ablation | None = None
    """The factor ablation (``experiments/fidelity.py``), when it has been run."""


def read_reproduction(path: Path = REPRODUCTION_JSON) -> Reproduction:
    return Reproduction.model_validate_json(Path(path).read_text())


# ----------------------------------------------------------------------------- markdown


def _ret(n: GroupNumbers) -> str:
    if n.mean is None:
        return "–"
    return f"{n.mean:.1f} ± {n.std or 0:.1f}"


def _interval(value: float | None, ci: tuple[float, float] | None, digits: int) -> str:
    if value is None:
        return "–"
    if ci is None:
        return _fmt(value, digits)
    return f"{_fmt(value, digits)} [{_fmt(ci[0], digits)}, {_fmt(ci[1], digits)}]"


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
        "How the checks decide (`ilpo/stats.py`, after Agarwal et al. 2021): *above* = the 95% "
        "stratified bootstrap interval of the difference of mean final returns excludes 0 and "
        "Welch's p < 0.05; *on par* = an equivalence test (TOST, two one-sided Welch tests) "
        "within 0.1 of the expert-random range, else *inconclusive* (two groups whose every "
        "seed scored one value at or below random are a floor effect: *cannot tell*); *about "
        "random*, *good*, "
        "*near* and *above a reference* = the mean's bootstrap interval on the right side of "
        "the threshold, with a one-sided t-test; p-values Holm-adjusted across each claim's "
        "tests. Bootstrap: 2,000 seeded replicates over seeds.",
        "",
        "Protocols used:",
        "",
    ]
    for name, text in rep.protocols.items():
        out.append(f"- **{name}**: {text}")
    likely = rep.ablation is not None and rep.ablation.favoured is not None
    if likely:
        out += [
            "",
            "Verdict: each claim as written (our setup, the protocol named). As most likely "
            "run: judged again on the setup the factor ablation favours, at the paper "
            "protocol (its last section says what each verdict rests on).",
        ]
    out += [
        "",
        "| claim | paper | where | verdict | "
        + ("as most likely run | " if likely else "")
        + "protocol | what was checked |",
        "|---|---|---|---|---|---|" + ("---|" if likely else ""),
    ]
    for c in rep.claims:
        cell = ""
        if likely and rep.ablation is not None:
            cell = f" {rep.ablation.as_likely_run.get(c.id, '–')} |"
        out.append(
            f"| {c.id} | {c.title} | {c.where} | **{c.verdict}** |{cell} {c.protocol or '–'} "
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
                "| env | method | expert | seeds done | final return (mean ± std) | 95% t-interval "
                "| IQM [95% bootstrap] | normalized | normalized IQM [95% bootstrap] "
                "| seeds collapsed | expert / random |",
                "|---|---|---|---|---|---|---|---|---|---|---|",
            ]
            for n in c.numbers:
                ci = "–" if n.ci95 is None else f"{n.ci95[0]:.1f} .. {n.ci95[1]:.1f}"
                refs = f"{_fmt(n.expert_return, 1)} / {_fmt(n.random_return, 1)}"
                out.append(
                    f"| {n.env} | {n.method} | {n.expert} | {n.finished}/{n.seeds} | {_ret(n)} "
                    f"| {ci} | {_interval(n.iqm, n.iqm_ci95, 1)} | {_fmt(n.normalized_score)} "
                    f"| {_interval(n.normalized_iqm, n.normalized_iqm_ci95, 2)} "
                    f"| {n.seeds_collapsed} of {n.finished} | {refs} |"
                )
        out += ["", "Checks:", ""]
        for ch in c.checks:
            mark = {True: "held", False: "failed", None: "not run"}[ch.passed]
            out.append(f"- {mark}: {ch.text}")
        if c.detectable:
            out += [
                "",
                "Smallest true differences these seeds could detect (two-sided test at 0.05, "
                "80% power): " + "; ".join(c.detectable) + ".",
            ]
    out += _tables_markdown(rep)
    if rep.ablation is not None:
        out += render_ablation(rep.ablation)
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

"""Every claim of the ILPO-MP paper, re-run by one command and shown beside the paper.

    python experiments/reproduce.py --protocol quick                 # all claims, quick budgets
    python experiments/reproduce.py --claims C2 C3 --protocol paper  # 12 seeds x 25 remaps
    python experiments/reproduce.py --report-only                    # report what exists

For each selected claim (``ilpo.paper.claims.CLAIMS``) the sweeps it needs run with
``ilpo.sweeps.runner``
into ``experiments/results/<protocol>-<env>/``, one sweep per environment and protocol, shared
by the claims that read it (C2 and C3: MountainCar). A sweep resumes what already finished
(the paper-protocol MountainCar sweep reuses ``experiments/results/mountaincar-protocol`` when
its config is the protocol's). The analysis claims (C7's clustering, C8 Table 1, C9 Table 2)
run ``experiments/table_variants.py`` (all rows at the paper protocol, the 5,000-sample ones
otherwise) into ``experiments/results/tables/``.

Then, and alone with ``--report-only``, REPRODUCTION.md (repository root) and its data
(``ilpo/assets/reproduction.json``, the dashboard's Paper page) are written from the results
on disk: per claim the results of the best protocol that has any (paper, then quick; claims
without results are 'not run'), its verdict and the checks behind it.
"""

from __future__ import annotations

import argparse
import shlex
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))  # table_variants beside this file

from ilpo.paper.ablation import Ablation
from ilpo.paper.claims import (
    CLAIMS,
    PROTOCOLS,
    REPRODUCTION_JSON,
    TABLE_ENVS,
    Claim,
    ClaimResult,
    Evidence,
    GroupNumbers,
    Protocol,
    Reproduction,
    SweepRef,
    choose_result,
    env_slug,
    env_sweep,
    get_claims,
    judge,
    render_figures,
    render_markdown,
    sweep_envs,
    table_reasons,
)
from ilpo.paper.factors import likely_claims, likely_dir, likely_sweep
from ilpo.paper.report import FIGURES
from ilpo.paper.variants import changed_envs
from ilpo.summary import read_summary
from ilpo.sweeps.runner import (
    Band,
    SweepConfig,
    SweepSummary,
    finalize_sweep,
    finished_only,
    format_sweep,
    read_sweep,
    run_sweep,
    summarize_dir,
    write_atomic,
)

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "experiments" / "results"
REPORT = ROOT / "REPRODUCTION.md"
TABLES = "tables"
REPORT_ORDER = ("paper", "quick")
ABLATION = RESULTS / "fidelity" / "ablation.json"
"""The factor ablation's rows, written by ``experiments/fidelity.py``."""


def read_ablation(path: Path = ABLATION) -> Ablation | None:
    return Ablation.model_validate_json(path.read_text()) if path.exists() else None


"""Protocols the report looks in, best first."""
LEGACY_DIRS = {("paper", "MountainCar-v0"): "mountaincar-protocol"}
"""Sweeps committed before this runner, reused when their config is the protocol's."""
BAND_POINTS = 100
ANALYSIS_PROTOCOL = (
    "expert-data analysis of 50,000 recorded transitions (Table 1 on a random 5,000, as in "
    "the paper), `experiments/table_variants.py`"
)

Log = Callable[[str], None]


def _log(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


def sweep_dir(results: Path, protocol: str, env: str, config: SweepConfig) -> Path:
    legacy = LEGACY_DIRS.get((protocol, env))
    if legacy is not None:
        previous = read_sweep(results / legacy)
        if previous is not None and previous.config == config:
            return results / legacy
    return results / f"{protocol}-{env_slug(env)}"


def run_claims(
    claims: Sequence[Claim], protocol: Protocol, results: Path, workers: int, log: Log = _log
) -> dict[str, float]:
    """Runs (resumes) every sweep and analysis the claims need; wall seconds per sweep."""
    walls: dict[str, float] = {}
    for env in sweep_envs(claims):
        config = env_sweep(env, protocol)
        directory = sweep_dir(results, protocol.name, env, config)
        log(f"{env}: {config.n_members} members ({protocol.name}) in {directory}")
        start = time.perf_counter()
        run_sweep(config, directory, workers=workers)
        summary = finalize_sweep(config, directory)
        walls[env] = time.perf_counter() - start
        log(format_sweep(summary))
        log(f"{env}: {walls[env]:.0f} s")
    if any(c.analysis for c in claims):
        import table_variants

        start = time.perf_counter()
        table_variants.run(
            list(TABLE_ENVS), results / TABLES, quick=protocol.name != "paper", log=log
        )
        walls["tables"] = time.perf_counter() - start
        log(f"table analyses: {walls['tables']:.0f} s")
    return walls


# ----------------------------------------------------------------------------- report


def _band(band: Band, limit: int = BAND_POINTS) -> Band:
    """At most ``limit`` points (every n-th), rounded: figure data, not statistics."""
    step = max(1, -(-len(band.steps) // limit))
    pick = slice(None, None, step)
    return Band(
        steps=band.steps[pick],
        mean=[round(v, 4) for v in band.mean[pick]],
        std=[round(v, 4) for v in band.std[pick]],
        n=band.n[pick],
    )


def _relative(path: Path) -> str:
    try:
        return str(path.resolve().relative_to(ROOT))
    except ValueError:
        return str(path)


def load_sweep(results: Path, protocol: Protocol, env: str) -> tuple[Path, SweepSummary] | None:
    """The protocol's sweep of ``env`` if its directory holds one of the same config."""
    config = env_sweep(env, protocol)
    directory = sweep_dir(results, protocol.name, env, config)
    previous = read_sweep(directory)
    if previous is None or previous.config != config:
        return None
    return directory, finished_only(summarize_dir(config, directory))


def group_seconds(config: SweepConfig, directory: Path) -> dict[str, float]:
    """Wall seconds of each finished group: its members' summaries carry the group's timings."""
    out: dict[str, float] = {}
    for group in config.groups():
        for seed in group.seeds:
            try:
                s = read_summary((group.member_dir(directory, seed) / "summary.json").read_text())
            except (OSError, ValueError):
                continue
            total = (s.timings or {}).get("total")
            if s.status == "succeeded" and total is not None:
                out[group.key] = round(float(total), 1)
                break
    return out


def sweep_ref(directory: Path, protocol: str, summary: SweepSummary) -> SweepRef:
    env = summary.config.env
    return SweepRef(
        key=directory.name,
        env=env,
        protocol=protocol,
        path=_relative(directory),
        config=summary.config,
        finished=sum(g.finished for g in summary.groups),
        members=sum(g.seeds for g in summary.groups),
        groups=[GroupNumbers.of(env, g) for g in summary.groups],
        return_curves={g.group: _band(g.return_curve) for g in summary.groups},
        unique_latents={g.group: _band(g.unique_latents) for g in summary.groups},
        group_seconds=group_seconds(summary.config, directory),
    )


def likely_sweeps(results: Path) -> dict[str, SweepSummary]:
    """The likely sweeps on disk (``likely_sweep``: C7's and C10's environments in the expert's
    observation space, run by ``experiments/fidelity.py --likely``), finished members only."""
    out = {}
    for env in changed_envs(sweep_envs(CLAIMS)):
        config, directory = likely_sweep(env), likely_dir(results, env)
        previous = read_sweep(directory)
        if previous is not None and previous.config == config:
            out[env] = finished_only(summarize_dir(config, directory))
    return out


def build(
    results: Path = RESULTS,
    order: Sequence[Protocol] = tuple(PROTOCOLS[p] for p in REPORT_ORDER),
    command: str = "python experiments/reproduce.py --report-only",
) -> Reproduction:
    """Every claim's verdict from what ``results`` holds now: per claim, of the protocols in
    ``order`` with any finished member for it, the first whose results decide it
    (``ilpo.paper.claims.choose_result``)."""
    import table_variants

    tables = table_variants.read_rows(results / TABLES)
    ablation = read_ablation()
    refs: dict[str, SweepRef] = {}
    read: dict[str, SweepRef] = {}
    used: dict[str, str] = {}
    out: list[ClaimResult] = []
    for claim in CLAIMS:
        judged: list[tuple[Protocol, ClaimResult]] = []
        for protocol in order:
            loaded = {
                env: load_sweep(results, protocol, env) for env in (n.env for n in claim.needs)
            }
            found = {env: v for env, v in loaded.items() if v is not None}
            if not any(g.finished for _, s in found.values() for g in s.groups):
                continue
            keys = []
            for directory, summary in found.values():
                ref = sweep_ref(directory, protocol.name, summary)
                read[ref.key] = ref
                keys.append(ref.key)
            evidence = Evidence({env: s for env, (_, s) in found.items()}, tables)
            judged.append((protocol, judge(claim, evidence, protocol.name, keys)))
        chosen = choose_result(judged)
        if chosen is not None:
            protocol, result = chosen
            used[protocol.name] = protocol.description
        else:
            result = judge(claim, Evidence({}, tables), None, [])
        if claim.analysis and not claim.needs:
            result = result.model_copy(update={"protocol": "analysis" if tables else None})
        if claim.analysis and tables:
            used["analysis"] = ANALYSIS_PROTOCOL
        refs.update({k: read[k] for k in result.sweeps})  # only the sweeps a claim shows
        out.append(result)
    return Reproduction(
        command=command,
        protocols=used,
        claims=out,
        sweeps=list(refs.values()),
        tables=tables,
        table_reasons=table_reasons(tables),
        ablation=None
        if ablation is None
        else likely_claims(ablation, out, tables, likely_sweeps(results)),
    )


def write_report(rep: Reproduction, report: Path = REPORT, data: Path = REPRODUCTION_JSON) -> None:
    data.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(data, rep.model_dump_json(indent=None) + "\n")
    figures = render_figures(rep)
    for name, svg in figures.items():  # beside the report, as its links expect
        path = report.parent / name
        path.parent.mkdir(parents=True, exist_ok=True)
        write_atomic(path, svg)
    # a sweep the report no longer reads (a better protocol judged its claim, the claim moved
    # to another environment) leaves no figure behind
    for old in sorted((report.parent / FIGURES).glob("*.svg")):
        if f"{FIGURES}/{old.name}" not in figures:
            old.unlink()
    write_atomic(report, render_markdown(rep))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--claims", nargs="+", default=None, help="claim ids (default: all)")
    parser.add_argument("--protocol", choices=sorted(PROTOCOLS), default="quick")
    parser.add_argument("--workers", type=int, default=2, help="sweep worker processes")
    parser.add_argument("--report-only", action="store_true",
                        help="only rewrite REPRODUCTION.md from the results on disk")  # fmt: skip
    parser.add_argument("--results", type=Path, default=RESULTS, help="results root")
    parser.add_argument("--report", type=Path, default=REPORT, help="Markdown report to write")
    parser.add_argument("--data", type=Path, default=REPRODUCTION_JSON,
                        help="its data (what the dashboard's Paper page reads)")  # fmt: skip
    args = parser.parse_args(argv)
    try:
        claims = get_claims(args.claims)
    except ValueError as exc:
        parser.error(str(exc))
    if args.workers < 1:
        parser.error("--workers must be at least 1")
    if not args.report_only:
        protocol = PROTOCOLS[args.protocol]
        _log(f"protocol {protocol.name}: {protocol.description}")
        run_claims(claims, protocol, args.results, args.workers)
    order = [PROTOCOLS[p] for p in REPORT_ORDER]
    if args.protocol not in REPORT_ORDER:  # smoke: reported only where nothing better exists
        order.append(PROTOCOLS[args.protocol])
    words = ["python", "experiments/reproduce.py", "--report-only"]
    if args.protocol not in REPORT_ORDER:
        words += ["--protocol", args.protocol]
    rep = build(args.results, order, shlex.join(words))
    write_report(rep, args.report, args.data)
    width = max(len(c.id) for c in rep.claims)
    for c in rep.claims:
        print(f"{c.id:<{width}}  {c.verdict:<15} {c.protocol or '-':<8} {c.reason[:160]}")
    print(f"wrote {args.report} and {args.data}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""The factor ablation of issue 27: what each difference between our setup and the paper's
most likely one does to the MountainCar claims (C2, C3), one factor at a time, then the setup
the factors favour at the paper protocol.

Each factor is one resumable ``ilpo sweep`` under ``experiments/results/fidelity/<factor>/``
at the paper's budgets (50,000 transitions, 20 pre-training and 50 latent epochs, Table 2's
|Z|) with fewer seeds and remaps for screening (4 x 5). The baseline is the committed paper
protocol (``experiments/results/mountaincar-protocol-native``: 12 seeds x 25 remaps, the same
budgets): a seed's value is the mean of its remaps either way, so the two estimate the same
seed-level mean, the screening one with fewer seeds (its interval says how much less). The
last factor, ``favoured-paper-protocol``, is the favoured setup at the baseline's own protocol
(12 x 25, every method and expert kind): like for like with the baseline, group by group, and
C2 and C3 judged on it whole.

For each factor's group: the change in mean final return against the baseline group of the
same method and expert kind (a stratified bootstrap 95 % interval and Welch's test,
``ilpo.stats.compare``), and the verdicts of C2 and C3 with that group in place of the
baseline's (every other group the baseline's). ``REPORT.md`` beside the sweeps is rewritten
after every finished sweep, with ``ablation.json`` (``ilpo.paper.ablation``), which
``experiments/reproduce.py`` puts in REPRODUCTION.md; a stopped run resumes where it stopped.

    .venv/bin/python experiments/fidelity.py [--only observation-expert] [--report-only]

``--likely C7 C10`` runs, instead, the sweeps of those claims' other changed environments
(Acrobot, the stochastic MountainCar) in the expert's observation space at the paper protocol,
under ``experiments/results/fidelity/favoured-<env>/`` (``ilpo.paper.factors.likely_sweep``).
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ilpo.atomic import write_atomic
from ilpo.paper.ablation import Ablation, FactorRun, render_ablation
from ilpo.paper.claims import CLAIMS, sweep_envs
from ilpo.paper.factors import ablation, likely_dir, likely_sweep
from ilpo.paper.variants import changed_envs
from ilpo.sweeps.aggregation import SweepSummary
from ilpo.sweeps.runner import (
    SweepConfig,
    finalize_sweep,
    format_sweep,
    read_sweep,
    run_sweep,
)

RESULTS = Path(__file__).resolve().parent / "results"
ROOT = RESULTS / "fidelity"
BASELINE = RESULTS / "mountaincar-protocol-native"
ENV = "MountainCar-v0"
CLAIM_IDS = ("C2", "C3")
SCREEN: dict[str, Any] = {"seeds": 4, "remaps": 5}
REFERENCE_EPISODES = 100
FAVOURED = "favoured-paper-protocol"
"""The setup REPRODUCTION.md shows each claim under "as most likely run"."""


@dataclass(frozen=True)
class Factor:
    """One difference from the paper's likely setup, as a sweep over the groups it touches."""

    name: str
    """Directory under ``experiments/results/fidelity``."""
    what: str
    """The setting, as the CLI writes it."""
    methods: list[str]
    experts: list[str]
    run: dict[str, Any] = field(default_factory=dict)
    """RunConfig fields beside the paper budgets (nested as in a run's config)."""
    protocol: dict[str, int] = field(default_factory=lambda: dict(SCREEN))
    """Seeds and remaps (the screening protocol unless stated)."""

    def protocol_label(self) -> str | None:
        if self.protocol == SCREEN:
            return None
        return f"{self.protocol['seeds']} seeds x {self.protocol['remaps']} remaps"


FACTORS: tuple[Factor, ...] = (
    Factor(
        "observation-expert",
        "--observation expert",  # the expert's VecNormalize statistics on every state
        ["ilpo", "ilpo-mp"],
        ["deterministic", "noisy"],
        {"observation": "expert"},
    ),
    Factor(
        "prior-standardized",
        "--prior-features standardized",  # the mode prior clusters standardised deltas
        ["ilpo-mp"],
        ["deterministic", "noisy"],
        {"prior_features": "standardized"},
    ),
    Factor(
        "noise-paper",
        "--experts noisy:0.4531",  # the noise at which our expert scores the paper's -186
        ["ilpo", "ilpo-mp"],
        ["noisy:0.4531"],
    ),
    Factor(
        "remap-original",
        "--remap.protocol original",  # evaluate in the training env, then restart it
        ["ilpo", "ilpo-mp"],
        ["deterministic", "noisy"],
        {"remap": {"protocol": "original"}},
    ),
    # The favoured setup, at the baseline's own protocol (12 x 25): the expert's observation
    # space, the one factor with a large effect on its own, and the paper's noisy expert
    # (-186, the return C3 is judged against). The standardised prior and the original
    # remapping loop changed no return significantly alone and stay at their defaults.
    Factor(
        FAVOURED,
        "--observation expert --experts deterministic noisy:0.4531",
        ["ilpo", "ilpo-mp", "guided"],
        ["deterministic", "noisy:0.4531"],
        {"observation": "expert"},
        {"seeds": 12, "remaps": 25},
    ),
)


def sweep_config(factor: Factor) -> SweepConfig:
    return SweepConfig.model_validate(
        {
            "name": f"fidelity {factor.name}",
            "env": ENV,
            "methods": factor.methods,
            "experts": factor.experts,
            "latents": {m: "paper" for m in factor.methods if m != "ilpo"},
            "run": {**factor.run, "reference_episodes": REFERENCE_EPISODES},
            **factor.protocol,
        }
    )


def ablation_now(baseline: SweepSummary) -> Ablation:
    runs = [
        FactorRun(
            name=f.name,
            setting=f.what,
            sweep=read_sweep(ROOT / f.name),
            protocol=f.protocol_label(),
        )
        for f in FACTORS
    ]
    return ablation(
        ENV,
        baseline,
        "`mountaincar-protocol-native` (the paper's budgets, 12 seeds x 25 remaps)",
        f"a sweep at the paper's budgets, {SCREEN['seeds']} seeds x {SCREEN['remaps']} remaps "
        f"(screening), references from {REFERENCE_EPISODES} episodes",
        CLAIM_IDS,
        runs,
        favoured=FAVOURED,
    )


def write(baseline: SweepSummary) -> str:
    """ablation.json (read by experiments/reproduce.py) and REPORT.md beside the sweeps."""
    result = ablation_now(baseline)
    write_atomic(ROOT / "ablation.json", result.model_dump_json(indent=1) + "\n")
    text = "\n".join(render_ablation(result)).lstrip("\n") + "\n"
    write_atomic(ROOT / "REPORT.md", text)
    return text


def run_likely(claim_ids: list[str], workers: int) -> int:
    """The claims' likely sweeps (``ilpo.paper.factors.likely_sweep``), resumable; then
    ``experiments/reproduce.py --report-only`` shows them as most likely run."""
    by_id = {c.id: c for c in CLAIMS}
    unknown = sorted(set(claim_ids) - set(by_id))
    if unknown:
        print(f"unknown claim(s) {unknown}; known: {sorted(by_id)}", file=sys.stderr)
        return 2
    envs = [e for e in changed_envs(sweep_envs([by_id[c] for c in claim_ids])) if e != ENV]
    if not envs:  # MountainCar's claims are the ablation's own (its favoured factor)
        print(f"{claim_ids} need no likely sweep beyond the ablation's", file=sys.stderr)
        return 2
    for env in envs:
        config, directory = likely_sweep(env), likely_dir(RESULTS, env)
        start = time.monotonic()
        print(f"== {env}: {config.n_members} members in {directory}", flush=True)
        run_sweep(config, directory, workers=workers)
        print(format_sweep(finalize_sweep(config, directory)))
        print(f"== {env} done in {time.monotonic() - start:.0f} s", flush=True)
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", nargs="*", default=None, help="factor names to run")
    parser.add_argument("--report-only", action="store_true")
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument(
        "--likely",
        nargs="+",
        metavar="CLAIM",
        help="run these claims' sweeps of the other changed environments (C7: Acrobot, C10: "
        "stochastic MountainCar) in the expert's observation space, at the paper protocol",
    )
    args = parser.parse_args(argv)
    baseline = read_sweep(BASELINE)
    if baseline is None:
        print(f"no baseline sweep at {BASELINE}", file=sys.stderr)
        return 2
    known = {f.name for f in FACTORS}
    unknown = set(args.only or ()) - known
    if unknown:
        print(f"unknown factor(s) {sorted(unknown)}; known: {sorted(known)}", file=sys.stderr)
        return 2
    ROOT.mkdir(parents=True, exist_ok=True)
    if args.likely:
        return run_likely(args.likely, args.workers)
    if not args.report_only:
        for factor in FACTORS:
            if args.only is not None and factor.name not in args.only:
                continue
            start = time.monotonic()
            print(f"== {factor.name}: {factor.what}", flush=True)
            run_sweep(sweep_config(factor), ROOT / factor.name, workers=args.workers)
            print(f"== {factor.name} done in {time.monotonic() - start:.0f} s", flush=True)
            write(baseline)
    print(write(baseline))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""How many steps before (or after) the unique-latent threshold each collapse signal flags.

For every run's ``metrics.jsonl`` the latent phase's logging windows are replayed through
the detector's signal rules (``ilpo.diagnostics.collapse.signal_flags``, the run's own
``collapse`` config from ``summary.json`` when there is one, else the defaults). The
reference is the paper's signal: the first window with ``latent/collapsed`` = 1 (a whole
``collapse.window`` of batches at or below ``collapse.threshold`` unique latents). The lead of
a signal is reference step - the step its flag was first raised: positive = earlier.

Runs logged before the signals existed still give three of them, derived from the logged
window fractions: the perplexity from ``latent/usage/<z>`` (exact: the window's counts
normalized), the choice/min-winner gap from ``usage`` vs ``min_wins`` (exact), the dead latents
at window granularity (a latent is chosen in a window when its usage there is > 0; marked
``~``). The mutual information, mode separation and probe need the new metrics.

    python experiments/collapse_lead.py RUNS/mc-protocol/ilpo-deterministic/seed-*/
    python experiments/collapse_lead.py runs/*/metrics.jsonl --json lead.json
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ilpo.config import CollapseConfig
from ilpo.diagnostics.collapse import USAGE_SIGNALS, signal_flags

SIGNALS = (
    "perplexity",
    "dead_latents",
    "mutual_information",
    "mode_separation",
    "choice_winner_gap",
    "probe_nmi",
)


@dataclass
class RunLead:
    path: str
    n_latents: int
    steps: int
    unique_flag: int | None
    """First step of a window with latent/collapsed = 1 (None: never)."""
    first_flag: dict[str, int | None] = field(default_factory=dict)
    derived: list[str] = field(default_factory=list)
    """Signals computed from the logged fractions (not logged themselves)."""
    quorum_flag: int | None = None
    """First step a quorum of voting signals (with a usage signal) was flagged."""

    def lead(self, signal: str) -> int | None:
        flagged = self.first_flag.get(signal)
        if flagged is None or self.unique_flag is None:
            return None
        return self.unique_flag - flagged


def _metrics_path(arg: str) -> Path:
    path = Path(arg)
    return path / "metrics.jsonl" if path.is_dir() else path


def _config(metrics: Path) -> CollapseConfig:
    summary = metrics.parent / "summary.json"
    if summary.exists():
        with open(summary) as fh:
            collapse = (json.load(fh).get("config") or {}).get("collapse")
        if collapse:  # settings of an older version of the detector are left out
            known = {k: v for k, v in collapse.items() if k in CollapseConfig.model_fields}
            return CollapseConfig.model_validate(known)
    return CollapseConfig()


def _windows(metrics: Path) -> list[dict[str, Any]]:
    rows = []
    with open(metrics) as fh:
        for line in fh:
            if '"latent/loss_min"' not in line:
                continue
            rows.append(json.loads(line))
    rows.sort(key=lambda r: r["step"])
    return rows


def _fractions(row: dict[str, Any], name: str, n_latents: int) -> list[float] | None:
    values = [row.get(f"latent/{name}/{z}") for z in range(n_latents)]
    return None if any(v is None for v in values) else [float(v) for v in values]


def replay(metrics: Path, config: CollapseConfig | None = None) -> RunLead:
    """The first flag step of every signal in one run's metrics."""
    config = config or _config(metrics)
    rows = _windows(metrics)
    if not rows:
        raise ValueError(f"{metrics}: no latent learning windows")
    keys = rows[0].keys()
    n_latents = sum(1 for k in keys if k.startswith("latent/usage/"))
    flags = signal_flags(config, n_latents)
    lead = RunLead(str(metrics), n_latents, int(rows[-1]["step"]), None)
    last_chosen = [0] * n_latents
    for row in rows:
        step = int(row["step"])
        if lead.unique_flag is None and row.get("latent/collapsed") == 1.0:
            lead.unique_flag = step
        usage = _fractions(row, "usage", n_latents)
        if usage is not None:
            last_chosen = [
                step if u > 0 else last for u, last in zip(usage, last_chosen, strict=True)
            ]
        values: dict[str, float] = {}
        for name in SIGNALS:
            logged = row.get(f"latent/{name}")
            if logged is not None:
                values[name] = float(logged)
        wins = _fractions(row, "min_wins", n_latents)
        if "perplexity" not in values and usage is not None:
            entropy = -sum(p * math.log(p) for p in usage if p > 0)
            values["perplexity"] = math.exp(entropy) / n_latents
            _derived(lead, "perplexity")
        if "choice_winner_gap" not in values and usage is not None and wins is not None:
            values["choice_winner_gap"] = 0.5 * sum(
                abs(u - w) for u, w in zip(usage, wins, strict=True)
            )
            _derived(lead, "choice_winner_gap")
        if "dead_latents" not in values and usage is not None:
            values["dead_latents"] = float(sum(step - t >= config.dead_after for t in last_chosen))
            _derived(lead, "dead_latents")
        if step <= config.warmup:
            continue
        for name, value in values.items():
            flag = flags[name]
            flag.observe(step, value)
            if flag.flagged and lead.first_flag.get(name) is None:
                lead.first_flag[name] = step
        voting = [f.name for f in flags.values() if f.votes and f.flagged]
        quorum = config.quorum > 0 and len(voting) >= config.quorum
        if quorum and lead.quorum_flag is None and any(v in USAGE_SIGNALS for v in voting):
            lead.quorum_flag = step
    for name in SIGNALS:
        lead.first_flag.setdefault(name, None)
    return lead


def _derived(lead: RunLead, name: str) -> None:
    if name not in lead.derived:
        lead.derived.append(name)


def _fmt(value: int | None) -> str:
    return "-" if value is None else f"{value:+d}"


def report(leads: list[RunLead]) -> dict[str, Any]:
    columns = [*SIGNALS, "quorum"]
    print(
        f"{'run':<52} {'|Z|':>3} {'steps':>6} {'unique@':>8} "
        + " ".join(f"{c[:11]:>11}" for c in columns)
    )
    for lead in leads:
        cells = []
        for name in SIGNALS:
            text = _fmt(lead.lead(name))
            cells.append(("~" if name in lead.derived and name == "dead_latents" else "") + text)
        quorum = (
            None
            if lead.quorum_flag is None or lead.unique_flag is None
            else lead.unique_flag - lead.quorum_flag
        )
        cells.append(_fmt(quorum))
        unique = "-" if lead.unique_flag is None else str(lead.unique_flag)
        name = lead.path if len(lead.path) <= 52 else "…" + lead.path[-51:]
        print(
            f"{name:<52} {lead.n_latents:>3} {lead.steps:>6} {unique:>8} "
            + " ".join(f"{c:>11}" for c in cells)
        )
    summary: dict[str, Any] = {}
    print("\nlead = steps before the unique-latent threshold flagged (positive: earlier)")
    for name in columns:
        if name == "quorum":
            values = [
                lead.unique_flag - lead.quorum_flag
                for lead in leads
                if lead.unique_flag is not None and lead.quorum_flag is not None
            ]
            flagged = sum(lead.quorum_flag is not None for lead in leads)
        else:
            values = [v for lead in leads if (v := lead.lead(name)) is not None]
            flagged = sum(lead.first_flag.get(name) is not None for lead in leads)
        both = len(values)
        stats = (
            {
                "mean": statistics.fmean(values),
                "median": statistics.median(values),
                "min": min(values),
                "max": max(values),
            }
            if values
            else {}
        )
        summary[name] = {"runs_flagged": flagged, "runs_compared": both, **stats}
        text = "no run with both flags"
        if values:
            text = f"mean {stats['mean']:+.0f}, median {stats['median']:+.0f}, "
            text += f"range [{stats['min']:+d}, {stats['max']:+d}]"
        print(f"  {name:<20} flagged in {flagged}/{len(leads)} runs, compared in {both}: {text}")
    unique = sum(lead.unique_flag is not None for lead in leads)
    print(f"  {'unique_latents':<20} flagged in {unique}/{len(leads)} runs (the reference)")
    return {"runs": [lead.__dict__ for lead in leads], "summary": summary}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", help="run directories or metrics.jsonl files")
    parser.add_argument("--json", default=None, help="also write the figures as JSON here")
    args = parser.parse_args(argv)
    leads = []
    for arg in args.runs:
        path = _metrics_path(arg)
        if not path.exists():
            print(f"skipping {arg}: no metrics.jsonl", file=sys.stderr)
            continue
        try:
            leads.append(replay(path))
        except ValueError as exc:
            print(f"skipping {arg}: {exc}", file=sys.stderr)
    if not leads:
        print("no runs", file=sys.stderr)
        return 1
    result = report(leads)
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

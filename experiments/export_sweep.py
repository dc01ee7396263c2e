"""Copies what a sweep needs to be reported and resumed into a small, committable folder.

    python experiments/export_sweep.py RUNS/mc-protocol experiments/results/mountaincar-protocol

For every finished member: its summary.json and its unique-latent series
(``unique_latents.json``, every ``--every``-th point, steps aligned across members); then
the sweep's ``sweep.json`` recomputed from those, and ``REPORT.md`` (final return per
(method, expert) beside the paper's reading). ``ilpo sweep ... --out DST`` resumes from DST:
finished members are kept, the rest run (their large metrics.jsonl and weights are
gitignored).
"""

from __future__ import annotations

import argparse
import shutil
from pathlib import Path

from ilpo.summary import read_summary
from ilpo.sweeps.runner import (
    SWEEP_FILE,
    SweepSummary,
    read_sweep,
    summarize_dir,
    write_atomic,
    write_unique_file,
)

# The paper's Fig. 5 / Fig. 8 reading for MountainCar (approximate, from the figures).
PAPER_MOUNTAINCAR = {
    ("ilpo", "deterministic"): "about random (-200): collapses early",
    ("ilpo-mp", "deterministic"): "better than ILPO",
    ("guided", "deterministic"): "better than ILPO",
    ("ilpo", "noisy"): "below ILPO-MP",
    ("ilpo-mp", "noisy"): "best, above the noisy expert (-186)",
    ("guided", "noisy"): "near ILPO-MP noisy",
}


def export(src: Path, dst: Path, every: int) -> int:
    previous = read_sweep(src)
    if previous is None:
        raise SystemExit(f"{src} holds no {SWEEP_FILE}")
    copied = 0
    for member_dir in sorted(src.glob("*/seed-*")):
        summary_path = member_dir / "summary.json"
        if (
            not summary_path.is_file()
            or read_summary(summary_path.read_text()).status != "succeeded"
        ):
            continue
        out = dst / member_dir.relative_to(src)
        out.mkdir(parents=True, exist_ok=True)
        write_unique_file(member_dir, every)
        for name in ("summary.json", "unique_latents.json"):
            shutil.copy2(member_dir / name, out / name)
        copied += 1
    summary = summarize_dir(previous.config, dst)
    write_atomic(dst / SWEEP_FILE, summary.model_dump_json(indent=1) + "\n")
    write_atomic(dst / "REPORT.md", report(summary))
    return copied


def report(summary: SweepSummary) -> str:
    """The table of final returns per (method, expert) beside the paper's reading."""
    lines = [
        f"# Sweep {summary.config.env}: {sum(g.finished for g in summary.groups)} of "
        f"{sum(g.seeds for g in summary.groups)} members finished",
        "",
        "| method | expert | seeds done | final return (mean ± std) | 95% interval | normalized"
        " | still collapsed | expert / random | paper (Fig. 5/8) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for g in summary.groups:
        r = g.final_return
        mean = "–" if r is None else f"{r.mean:.1f} ± {r.std or 0:.1f}"
        ci = "–" if r is None or r.ci95 is None else f"{r.ci95[0]:.1f} .. {r.ci95[1]:.1f}"
        score = "–" if g.normalized_score is None else f"{g.normalized_score:.2f}"
        refs = f"{g.expert_return or float('nan'):.1f} / {g.random_return or float('nan'):.1f}"
        paper = PAPER_MOUNTAINCAR.get((g.method, g.expert_kind), "")
        lines.append(
            f"| {g.method} | {g.expert} | {g.finished}/{g.seeds} | {mean} | {ci} | {score}"
            f" | {g.seeds_collapsed} of {g.finished} | {refs} | {paper} |"
        )
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("src", type=Path)
    parser.add_argument("dst", type=Path)
    parser.add_argument("--every", type=int, default=8, help="keep every n-th unique-latent point")
    args = parser.parse_args()
    n = export(args.src, args.dst, args.every)
    print(f"exported {n} finished members to {args.dst}")
    print((args.dst / "REPORT.md").read_text())


if __name__ == "__main__":
    main()

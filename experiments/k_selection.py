"""Which cluster-count criterion picks the k that ILPO-MP returns best with (issue 15)?

Reads the k-grid sweeps of ``experiments/k_grid.py`` (``k-grid-<env>-<expert>/sweep.json``:
ILPO-MP's final return for a grid of k), runs every action-free criterion of
``ilpo.diagnostics.kcriteria`` on the same recorded dataset, and scores each by its regret:

    regret = max over measured k of mean return(k) - mean return(k chosen by the criterion)

(means over training seeds; each seed's return is the mean over its remappings). A chosen k
that was not measured is scored at the nearest measured k (ties: the smaller), and the table
says so. Regrets are compared across environments in normalised units, regret / (expert
return - random return), so that LunarLander's hundreds and CartPole's tens weigh alike.

**Winner**: the action-free criterion with the least mean normalised regret over the
environments measured so far (ties: the smaller worst-case normalised regret, then the
order of ``kcriteria.CRITERIA``, which starts with the paper's argmin). The paper's Table 2
k and ILPO's |Z| = number of actions are listed as references, not candidates. The
empirical mode (a short sweep that acts in the environment) is simulated from the grid
itself: seed 0 picks among its default candidates, the other seeds judge; also a reference.

Writes the tables between the marker comments of docs/analysis.md, the whole evidence to
experiments/results/k-selection.json and the return-vs-k table the analysis page plots to
ilpo/assets/return_vs_k.json. Works on partial results: environments without a sweep are
listed as pending; groups still running are left out.

    .venv/bin/python experiments/k_selection.py [--results experiments/results]
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from k_grid import PROTOCOLS, SETUPS, Setup, dataset_config, observed_points  # noqa: E402

from ilpo.data.datasets import cached_dataset_path, load_dataset  # noqa: E402
from ilpo.diagnostics import kcriteria  # noqa: E402
from ilpo.diagnostics.kcriteria import (  # noqa: E402
    CRITERIA,
    DEFAULT_CRITERION,
    all_choices,
)
from ilpo.diagnostics.kempirical import EmpiricalKConfig  # noqa: E402
from ilpo.diagnostics.return_vs_k import ReturnAtK, ReturnVsK, ReturnVsKTable  # noqa: E402
from ilpo.diagnostics.selection import sweep_disparities  # noqa: E402
from ilpo.environments.registry import env_info  # noqa: E402
from ilpo.sweeps.runner import SweepSummary, read_sweep  # noqa: E402

REPO = HERE.parent
BEGIN, END = "<!-- k-selection:begin -->", "<!-- k-selection:end -->"


def markers(setup: Setup) -> tuple[str, str]:
    """The comments around a setup's generated section of docs/analysis.md."""
    if setup.name == "as-written":
        return BEGIN, END
    return f"<!-- k-selection-{setup.name}:begin -->", f"<!-- k-selection-{setup.name}:end -->"


K_MIN, K_MAX = 2, 20
#: The cached choices are only reused for the same criteria code (flipping the default
#: criterion does not change any choice).
_SOURCE = Path(kcriteria.__file__).read_text(encoding="utf-8").splitlines()
CODE = hashlib.sha1(
    "\n".join(line for line in _SOURCE if not line.startswith("DEFAULT_CRITERION")).encode()
).hexdigest()[:12]


def protocol_text(name: str) -> str:
    spec = PROTOCOLS[name]
    run = spec["run"]
    latent = run.get("latent", {}).get("epochs", 50)
    pre = run.get("pretrain", {}).get("epochs", 20)
    return (
        f"{name} protocol: {spec['seeds']} seeds x {spec['remaps']} remaps, latent learning "
        f"{latent} epochs, pre-training {pre} epochs, 50,000 transitions"
    )


# ---------------------------------------------------------------------------- measured


def measured(summary: SweepSummary) -> dict[int, dict[str, Any]]:
    """Per finished k: seeds, mean, std, collapsed seeds and the per-seed returns."""
    out: dict[int, dict[str, Any]] = {}
    for g in summary.groups:
        if g.final_return is None or len(g.latents) != 1:
            continue
        k = g.latents[0]
        seeds = {
            m.seed: m.final_return
            for m in summary.members
            if m.group == g.group and m.status == "succeeded" and m.final_return is not None
        }
        out[k] = {
            "k": k,
            "seeds": g.finished,
            "mean": g.final_return.mean,
            "std": g.final_return.std,
            "seeds_collapsed": g.seeds_collapsed,
            "per_seed": seeds,
            "expert_return": g.expert_return,
            "random_return": g.random_return,
        }
    return out


def nearest(k: int, ks: list[int]) -> int:
    return min(ks, key=lambda m: (abs(m - k), m))


def regret_at(
    k: int, table: dict[int, dict[str, Any]], scale: float, grid: list[int]
) -> dict[str, Any]:
    """Regret of choosing ``k`` on the measured ``table``: a k outside the experiment's
    ``grid`` is scored at the nearest grid k (ties: the smaller), said so in ``note``; a grid
    k not finished yet leaves the regret None (pending)."""
    ks = sorted(table)
    best_k = max(ks, key=lambda m: (table[m]["mean"], -m))
    at = k if k in grid else nearest(k, grid)
    note = None if at == k else f"k={k} is not in the grid: scored at the nearest grid k={at}"
    if at not in table:
        return {"k": k, "scored_at": at, "note": f"k={at} not measured yet", "regret": None,
                "normalized_regret": None}  # fmt: skip
    regret = table[best_k]["mean"] - table[at]["mean"]
    return {
        "k": k,
        "scored_at": at,
        "note": note,
        "regret": regret,
        "normalized_regret": regret / scale if scale > 0 else None,
        "within_noise": regret <= 2.0 * diff_se(table[best_k], table[at]),
    }


def diff_se(a: dict[str, Any], b: dict[str, Any]) -> float:
    """Standard error of the difference of two means over seeds (0 with one seed each)."""
    var = sum((r["std"] or 0.0) ** 2 / max(r["seeds"], 1) for r in (a, b))
    return float(np.sqrt(var))


def empirical_simulated(table: dict[int, dict[str, Any]], scale: float) -> dict[str, Any] | None:
    """The empirical mode replayed on the grid: seed 0 picks among the default candidates,
    the mean over the other seeds scores the pick against the best k by the same seeds."""
    candidates = [k for k in EmpiricalKConfig().candidates if k in table]
    judged = {
        k: [r for s, r in row["per_seed"].items() if s != 0]
        for k, row in table.items()
        if 0 in row["per_seed"] and len(row["per_seed"]) > 1
    }
    candidates = [k for k in candidates if k in judged]
    if len(candidates) < 2:
        return None
    pick = max(candidates, key=lambda k: (table[k]["per_seed"][0], -k))
    means = {k: float(np.mean(v)) for k, v in judged.items()}
    best = max(means.values())
    regret = best - means[pick]
    return {
        "k": pick,
        "scored_at": pick,
        "candidates": candidates,
        "note": f"seed 0 picked among {candidates}; seeds 1.. judge",
        "regret": regret,
        "normalized_regret": regret / scale if scale > 0 else None,
    }


# --------------------------------------------------------------------------- criteria


def criteria_on_dataset(
    env: str, expert: str, cache: dict[str, Any], observation: str = "raw"
) -> dict[str, Any] | None:
    """Every criterion's choice on the run's recorded dataset, in the run's observation
    space (reused from ``cache``)."""
    path = cached_dataset_path(dataset_config(env, expert))
    space = "" if observation == "raw" else f":{observation}"
    key = f"{path.name}:{CODE}:{K_MIN}-{K_MAX}{space}"
    if cache.get("key") == key:
        return cache
    if not path.exists():  # never recorded here: the experiment records it when it gets there
        return None
    t0 = time.perf_counter()
    dataset = load_dataset(path, env_id=env)
    points = observed_points(dataset.transitions, env, observation)
    sweep = sweep_disparities(points, K_MIN, K_MAX)
    choices = all_choices(points, sweep.ks, sweep.transitions_vs_clusters, sweep.all_labels())
    print(f"[k-selection] {env} {expert}: criteria in {time.perf_counter() - t0:.0f} s", flush=True)
    return {
        "key": key,
        "dataset": str(path),
        "k": sweep.ks,
        "transitions_vs_clusters": sweep.transitions_vs_clusters,
        "choices": {name: c.model_dump() for name, c in choices.items()},
    }


# ------------------------------------------------------------------------------ tables


def fmt_ret(row: dict[str, Any]) -> str:
    std = "" if row["std"] is None else f" ± {row['std']:.1f}"
    return f"{row['mean']:.1f}{std}"


def env_section(entry: dict[str, Any]) -> list[str]:
    env, expert = entry["env"], entry["expert"]
    lines = [f"#### {env}, {expert} expert", ""]
    if entry["status"] == "pending":
        return [*lines, f"Pending: {entry['reason']}.", ""]
    table = {int(k): v for k, v in entry["table"].items()}
    crit = entry.get("criteria") or {}
    picks: dict[int, list[str]] = {}
    for name, c in (crit.get("choices") or {}).items():
        picks.setdefault(c["k"], []).append(name)
    refs = ((entry["paper_k"], "paper Table 2"), (entry["n_actions"], "number of actions"))
    for k, label in refs:
        picks.setdefault(k, []).insert(0, label)
    missing = [k for k in entry["grid"] if k not in table]
    lines.append(
        f"Random policy {entry['random_return']:.1f}, expert {entry['expert_return']:.1f}."
        + (f" Not measured yet: k = {', '.join(map(str, missing))}." if missing else "")
    )
    lines += [
        "",
        "| k | seeds | final return (mean ± std over seeds) | seeds collapsed | chosen by |",
        "| --- | --- | --- | --- | --- |",
    ]
    best = max(table, key=lambda k: (table[k]["mean"], -k))
    for k in sorted(table):
        row = table[k]
        who = picks.get(k, [])
        ret = f"**{fmt_ret(row)}**" if k == best else fmt_ret(row)
        lines.append(
            f"| {k} | {row['seeds']} | {ret} | {row['seeds_collapsed']} | {', '.join(who)} |"
        )
    lines.append("")
    return lines


def regret_section(report: dict[str, Any]) -> list[str]:
    done = [e for e in report["entries"] if e["status"] != "pending"]
    if not done:
        return ["No environment has measured returns yet.", ""]
    head = "| criterion | " + " | ".join(f"{e['env']} {e['expert'][:3]}." for e in done)
    lines = [
        "Chosen k: regret in return units / normalised by (expert - random); (5→4): k = 5 is "
        "not in the grid and is scored at the nearest grid k; pending: its k is not measured "
        "yet; ≈: the regret is within 2 standard errors of the difference of the two means "
        "(seed noise). Last column: the mean over the environments counted for the winner.",
        "",
        head + " | mean normalised regret |",
        "| --- |" + " --- |" * (len(done) + 1),
    ]
    names = [*CRITERIA, "empirical (simulated)", "paper Table 2 k", "number of actions"]
    for name in names:
        cells = []
        for e in done:
            r = e["regrets"].get(name)
            if r is None:
                cells.append("-")
                continue
            if r["regret"] is None:
                cells.append(f"{r['k']}: pending")
                continue
            k = f"{r['k']}" if r["scored_at"] == r["k"] else f"({r['k']}→{r['scored_at']})"
            norm = "" if r["normalized_regret"] is None else f" / {r['normalized_regret']:.2f}"
            noise = " ≈" if r.get("within_noise") and r["regret"] > 0 else ""
            cells.append(f"{k}: {r['regret']:.1f}{norm}{noise}")
        mean = report["mean_normalized_regret"].get(name)
        label = f"**{name}**" if name == report["winner"] else name
        lines.append(
            f"| {label} | " + " | ".join(cells) + f" | {'-' if mean is None else f'{mean:.3f}'} |"
        )
    lines.append("")
    return lines


def choices_section(report: dict[str, Any]) -> list[str]:
    """Each criterion's k on every recorded dataset (measured or not), with its flags."""
    envs = [e for e in report["entries"] if (e.get("criteria") or {}).get("choices")]
    if not envs:
        return ["No dataset recorded yet.", ""]
    lines = [
        "On each environment's recorded dataset (seed 0, 50,000 transitions, k = 2..20); "
        "runner-up and margin in brackets, *flat* / *ambiguous* as the criterion reports.",
        "",
        "| criterion | " + " | ".join(f"{e['env']} {e['expert'][:3]}." for e in envs) + " |",
        "| --- |" + " --- |" * len(envs),
    ]
    for name in CRITERIA:
        cells = []
        for e in envs:
            c = e["criteria"]["choices"].get(name)
            if c is None:
                cells.append("-")
                continue
            flag = " *flat*" if c["flat"] else " *ambiguous*" if c["ambiguous"] else ""
            cells.append(f"{c['k']} ({c['runner_up']}, {c['margin']:.2f}){flag}")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    lines.append("| paper Table 2 | " + " | ".join(str(e["paper_k"]) for e in envs) + " |")
    lines.append("")
    return lines


def winner_line(report: dict[str, Any]) -> str:
    default = f"`DEFAULT_CRITERION` is `{report['default_criterion']}`"
    if report["winner_basis"] == "complete":
        return (
            f"**Winner: `{report['winner']}`** (least mean normalised regret over the "
            f"{report['measured_envs']} complete environment(s); {default})."
        )
    if report["winner_basis"] == "provisional":
        return (
            f"**Provisional winner: `{report['winner']}`**: no environment has every grid k "
            f"measured yet; least mean normalised regret over the measured k of "
            f"{report['measured_envs']} partial environment(s) ({default})."
        )
    return f"No winner yet: nothing measured ({default})."


def markdown(report: dict[str, Any], setup: Setup = SETUPS["as-written"]) -> str:
    begin, end = markers(setup)
    pending = [f"{e['env']} {e['expert']}" for e in report["entries"] if e["status"] == "pending"]
    lines = [
        begin,
        "<!-- generated by experiments/k_selection.py: edits here are overwritten -->",
        "",
        f"Ground truth: {report['protocol']} (experiments/k_grid.py); each seed's return is the "
        "mean over its remappings, the table shows mean ± std over seeds and how many seeds "
        "ended collapsed. Bold: the best measured k.",
        "",
        winner_line(report),
        "",
    ]
    if pending:
        lines += [f"Pending (no results yet): {', '.join(pending)}.", ""]
    lines += ["### Regret per criterion", "", *regret_section(report)]
    lines += ["### Chosen k per criterion", "", *choices_section(report), "### Return vs k", ""]
    for entry in report["entries"]:
        lines += env_section(entry)
    lines.append(end)
    return "\n".join(lines)


def write_docs(path: Path, block: str, setup: Setup = SETUPS["as-written"]) -> None:
    begin, end = markers(setup)
    text = path.read_text(encoding="utf-8")
    if begin in text and end in text:
        head, rest = text.split(begin, 1)
        tail = rest.split(end, 1)[1]
        text = head + block + tail
    else:
        text = text.rstrip("\n") + "\n\n" + block + "\n"
    path.write_text(text, encoding="utf-8")


# -------------------------------------------------------------------------------- main


def evaluate(
    results: Path, protocol: str, cache: dict[str, Any], setup: Setup = SETUPS["as-written"]
) -> dict[str, Any]:
    entries: list[dict[str, Any]] = []
    observation = setup.run.get("observation", "raw")
    for (env, expert), paper_k in setup.targets.items():
        out = results / setup.dirname(env, expert, protocol)
        base: dict[str, Any] = {"env": env, "expert": expert, "paper_k": paper_k}
        base["n_actions"] = env_info(env).n_actions
        summary = read_sweep(out) if (out / "sweep.json").is_file() else None
        table = measured(summary) if summary is not None else {}
        if len(table) < 2:
            reason = "no sweep yet" if summary is None else f"{len(table)} k finished"
            # The choices are shown (and cached) already when the dataset is recorded.
            crit = criteria_on_dataset(env, expert, cache.get(f"{env}:{expert}", {}), observation)
            entries.append({**base, "status": "pending", "reason": reason, "criteria": crit})
            continue
        grid_file = out / "k_grid.json"
        grid_info = json.loads(grid_file.read_text()) if grid_file.is_file() else {}
        grid = [g for g in summary.groups if g.method == "ilpo-mp"]
        grid_ks = sorted(summary.config.latents_of("ilpo-mp"))  # type: ignore[type-var]
        rows = [r for r in table.values()]
        expert_ret = float(np.mean([r["expert_return"] for r in rows if r["expert_return"]]))
        random_ret = float(np.mean([r["random_return"] for r in rows if r["random_return"]]))
        scale = expert_ret - random_ret
        crit = criteria_on_dataset(env, expert, cache.get(f"{env}:{expert}", {}), observation)
        regrets: dict[str, Any] = {}
        if crit is not None:
            for name, c in crit["choices"].items():
                regrets[name] = regret_at(c["k"], table, scale, grid_ks)
        regrets["paper Table 2 k"] = regret_at(paper_k, table, scale, grid_ks)
        regrets["number of actions"] = regret_at(base["n_actions"], table, scale, grid_ks)
        emp = empirical_simulated(table, scale)
        if emp is not None:
            regrets["empirical (simulated)"] = emp
        entries.append({
            **base,
            "status": "complete" if len(table) == len(grid) and summary.status == "succeeded"
            else "partial",
            "grid": [int(k) for k in grid_ks],
            "selected_k_argmin": grid_info.get("selected_k"),
            "expert_return": expert_ret,
            "random_return": random_ret,
            "table": {str(k): {kk: v for kk, v in row.items() if kk != "per_seed"}
                      | {"per_seed": {str(s): r for s, r in row["per_seed"].items()}}
                      for k, row in sorted(table.items())},
            "criteria": crit,
            "regrets": regrets,
        })  # fmt: skip
    return {"entries": entries}


def rank(report: dict[str, Any]) -> None:
    """The winner over the complete environments (every grid k measured); while none is
    complete, a provisional winner over the partial ones, each criterion's mean taken over
    the environments where its k is measured."""
    complete = [e for e in report["entries"] if e["status"] == "complete"]
    partial = [e for e in report["entries"] if e["status"] == "partial"]
    basis, envs = ("complete", complete) if complete else ("provisional", partial)
    names = [*CRITERIA, "empirical (simulated)", "paper Table 2 k", "number of actions"]
    mean: dict[str, float | None] = {}
    worst: dict[str, float | None] = {}
    scored: dict[str, int] = {}
    for name in names:
        vals = [
            e["regrets"][name]["normalized_regret"]
            for e in envs
            if name in e["regrets"] and e["regrets"][name]["normalized_regret"] is not None
        ]
        # On complete data only criteria scored on every environment are comparable.
        ok = bool(vals) and (basis == "provisional" or len(vals) == len(envs))
        mean[name] = float(np.mean(vals)) if ok else None
        worst[name] = float(np.max(vals)) if ok else None
        scored[name] = len(vals)
    eligible = [n for n in CRITERIA if mean[n] is not None]
    winner = (
        min(eligible, key=lambda n: (mean[n], worst[n], CRITERIA.index(n)))
        if eligible
        else DEFAULT_CRITERION
    )
    report.update(
        mean_normalized_regret=mean,
        worst_normalized_regret=worst,
        scored_envs=scored,
        winner=winner,
        winner_basis=basis if eligible else "none",
        measured_envs=len(envs),
        default_criterion=DEFAULT_CRITERION,
    )


def asset(report: dict[str, Any], protocol: str) -> ReturnVsKTable:
    entries = []
    for e in report["entries"]:
        if e["status"] == "pending":
            continue
        choices = {n: c["k"] for n, c in ((e.get("criteria") or {}).get("choices") or {}).items()}
        entries.append(
            ReturnVsK(
                env=e["env"],
                expert=e["expert"],
                protocol=protocol_text(protocol),
                points=[
                    ReturnAtK(
                        k=int(k),
                        seeds=row["seeds"],
                        mean=row["mean"],
                        std=row["std"],
                        seeds_collapsed=row["seeds_collapsed"],
                    )
                    for k, row in e["table"].items()
                ],
                paper_k=e["paper_k"],
                selected_k=choices.get(DEFAULT_CRITERION),
                choices=choices,
                expert_return=e["expert_return"],
                random_return=e["random_return"],
                complete=e["status"] == "complete",
            )
        )
    return ReturnVsKTable(winner=report["winner"], entries=entries)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--results", type=Path, default=HERE / "results",
                        help="where the k-grid sweeps are (read only)")  # fmt: skip
    parser.add_argument("--protocol", choices=sorted(PROTOCOLS), default="quick")
    parser.add_argument("--setup", choices=sorted(SETUPS), default="as-written",
                        help="favoured: the grids of k_grid.py --setup favoured, in their own "
                        "section, json and no page asset")  # fmt: skip
    parser.add_argument("--json", type=Path, default=None,
                        help="default results/k-selection[-<setup>].json")  # fmt: skip
    parser.add_argument("--docs", type=Path, default=REPO / "docs" / "analysis.md")
    parser.add_argument("--asset", type=Path, default=None,
                        help="default (as-written only) ilpo/assets/return_vs_k.json")  # fmt: skip
    parser.add_argument(
        "--recompute", action="store_true", help="recompute the criteria cached in --json"
    )
    args = parser.parse_args(argv)
    setup = SETUPS[args.setup]
    protocol = setup.protocol or args.protocol
    as_written = setup.name == "as-written"
    json_path: Path = args.json or HERE / "results" / (
        "k-selection.json" if as_written else f"k-selection-{setup.name}.json"
    )
    asset_path: Path | None = args.asset or (
        REPO / "ilpo" / "assets" / "return_vs_k.json" if as_written else None
    )
    cache: dict[str, Any] = {}
    if json_path.is_file() and not args.recompute:
        for e in json.loads(json_path.read_text()).get("entries", []):
            if e.get("criteria"):
                cache[f"{e['env']}:{e['expert']}"] = e["criteria"]
    report = evaluate(args.results, protocol, cache, setup)
    what = protocol_text(protocol) + ("" if as_written else f"; {setup.what}")
    report = {"protocol": what, "setup": setup.name, "grid": list(setup.grid), **report}
    rank(report)
    json_path.parent.mkdir(parents=True, exist_ok=True)
    json_path.write_text(json.dumps(report, indent=1, allow_nan=False) + "\n")
    write_docs(args.docs, markdown(report, setup), setup)
    if asset_path is not None:
        asset_path.write_text(asset(report, protocol).model_dump_json(indent=1) + "\n")
    for name, mean in report["mean_normalized_regret"].items():
        print(f"  {name:<24} mean normalised regret {'-' if mean is None else f'{mean:.3f}'}")
    flip = "" if report["winner"] == DEFAULT_CRITERION else "  <- differs: flip it?"
    print(f"[k-selection] winner ({report['winner_basis']}): {report['winner']} on "
          f"{report['measured_envs']} env(s); "
          f"DEFAULT_CRITERION = {DEFAULT_CRITERION}{flip}")  # fmt: skip
    also = f", {asset_path}" if asset_path else ""
    print(f"wrote {json_path}, {args.docs} (marked section){also}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

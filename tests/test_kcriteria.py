"""Cluster-count criteria (ilpo.diagnostics.kcriteria), the empirical choice and the regret
tables of experiments/k_selection.py (issue 15)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from ilpo.diagnostics import kcriteria as kc
from ilpo.diagnostics.kempirical import EmpiricalKConfig, choice_from_sweep
from ilpo.diagnostics.return_vs_k import ReturnVsKTable
from ilpo.diagnostics.selection import (
    AnalysisConfig,
    analyze_dataset,
    choose_latents,
    format_report,
    sweep_disparities,
)
from ilpo.priors import Dendrogram
from ilpo.sweeps.runner import MemberRecord, SweepConfig, aggregate


def simplex_blobs(k: int, per: int, seed: int = 0, spread: float = 0.05) -> np.ndarray:
    """k tight blobs at the vertices of a rotated, shifted regular simplex (the obvious k)."""
    rng = np.random.default_rng(seed)
    rotation, _ = np.linalg.qr(rng.normal(size=(k, k)))
    centres = 10.0 * rotation + rng.normal(size=k)
    x = np.concatenate([c + spread * rng.normal(size=(per, k)) for c in centres])
    return x[rng.permutation(len(x))]


def choices_of(x: np.ndarray, k_max: int = 12) -> dict[str, kc.KChoice]:
    sweep = sweep_disparities(x, 2, k_max)
    return kc.all_choices(x, sweep.ks, sweep.transitions_vs_clusters, sweep.all_labels())


# ------------------------------------------------------------------------ known modes


@pytest.mark.parametrize("k", [3, 5, 8])
def test_every_criterion_finds_the_number_of_blobs(k: int) -> None:
    # Given transitions in k well-separated blobs at the vertices of a simplex
    x = simplex_blobs(k, 40, seed=k)
    # When every criterion runs on the Ward cuts k = 2..12
    choices = choices_of(x)
    # Then each one chooses k, and none calls the data flat
    assert {name: c.k for name, c in choices.items()} == dict.fromkeys(kc.CRITERIA, k)
    assert not any(c.flat for c in choices.values())
    for c in choices.values():
        assert c.runner_up is not None and c.runner_up != k and 0 <= c.margin <= 1
        assert len(c.scores) == len(c.ks) == 11


def test_clear_blobs_are_not_ambiguous_for_the_curve_rules() -> None:
    choices = choices_of(simplex_blobs(4, 40, seed=1))
    for name in ("argmin", "first_local_min", "knee", "gap", "silhouette"):
        assert not choices[name].ambiguous, choices[name]


def test_first_local_minimum_and_knee_on_constructed_curves() -> None:
    ks = list(range(2, 10))
    # Given a curve with a first dip at k=3 and its lowest point at k=7
    curve = [0.6, 0.3, 0.5, 0.45, 0.4, 0.2, 0.35, 0.5]
    # Then the argmin is 7 with runner-up 3, the first local minimum 3 with runner-up 7
    assert (kc.argmin_k(ks, curve).k, kc.argmin_k(ks, curve).runner_up) == (7, 3)
    first = kc.first_local_min_k(ks, curve)
    assert (first.k, first.runner_up) == (3, 7)
    # Given a disparity that falls steeply to k=4, then creeps down: the knee is 4
    falling = [0.9, 0.5, 0.15, 0.14, 0.13, 0.12, 0.11, 0.10]
    assert kc.knee_k(ks, falling).k == 4
    assert kc.argmin_k(ks, falling).warnings[-1].startswith("at the end of the sweep")


# --------------------------------------------------------------------- flat, ambiguous


def test_flat_curve_is_flagged_by_the_curve_criteria() -> None:
    ks = list(range(2, 21))
    flat = list(0.5 + 0.001 * np.random.default_rng(0).normal(size=len(ks)))
    for fn in (kc.argmin_k, kc.first_local_min_k, kc.knee_k):
        choice = fn(ks, flat)
        assert choice.flat and choice.ambiguous
        assert any(w.startswith("flat") for w in choice.warnings) or fn is kc.knee_k


def test_structureless_noise_is_flagged() -> None:
    # Given transitions that are isotropic Gaussian noise (no modes at all), 2 and 16 dims
    for dims, n in ((2, 600), (16, 400)):
        noise = np.random.default_rng(dims).normal(size=(n, dims))
        choices = choices_of(noise, k_max=10)
        # Then the gap statistic finds no cluster structure (k = 1 passes its rule): flat
        gap = choices["gap"]
        assert gap.flat and gap.ambiguous and "no cluster structure" in gap.warnings[0]
    # and in many dimensions the silhouette is flat too (every cut about as good)
    assert choices["silhouette"].flat
    # (the disparity rules have their own verdict, the clusterability threshold: test_selection)


def test_analysis_notes_when_the_gap_finds_no_structure() -> None:
    from tests.test_selection import make_dataset

    noise = np.random.default_rng(0).normal(size=(300, 2))
    result = analyze_dataset(
        make_dataset(noise), AnalysisConfig(k_max=10, pca_samples=0, criterion="argmin")
    )
    assert any("gap statistic finds no cluster structure" in n for n in result["notes"])
    assert "gap statistic finds no cluster structure" in format_report(result)


def test_within_sum_of_squares_from_the_merge_heights() -> None:
    x = np.random.default_rng(2).normal(size=(200, 3))
    tree = Dendrogram(x)
    for k in (2, 5):
        labels = tree.cut(k)
        direct = sum(((x[labels == c] - x[labels == c].mean(0)) ** 2).sum() for c in range(k))
        assert kc.within_ss(tree, k) == pytest.approx(direct, rel=1e-9)


def test_choice_from_scores_refuses_bad_input() -> None:
    with pytest.raises(ValueError, match="one score per k"):
        kc.choice_from_scores("x", [2, 3], [0.1], "lower", 0.01)
    with pytest.raises(ValueError, match="finite"):
        kc.choice_from_scores("x", [2, 3], [0.1, float("nan")], "lower", 0.01)


# ------------------------------------------------------------------ config, analysis


def test_analysis_reports_every_criterion_and_the_configured_one(tmp_path: Path) -> None:
    from tests.test_selection import make_dataset

    # Given 4 blobs, analysed with the stability criterion
    data = make_dataset(simplex_blobs(4, 30, seed=4))
    config = AnalysisConfig(k_max=8, criterion="stability", heatmap_samples=0, pca_samples=0)
    result = analyze_dataset(data, config)
    sel = result["selection"]
    # Then the result (version 2) names it, with its evidence and every criterion's choice
    assert result["version"] == 2 and sel["criterion_name"] == "stability"
    ev, criteria = result["evidence"], result["criteria"]
    assert sel["chosen_k"] == ev["k"] == 4 and ev["criterion"] == "stability"
    assert list(criteria) == list(kc.CRITERIA) and ev == criteria["stability"]
    assert (sel["runner_up"], sel["margin"], sel["flat"], sel["ambiguous"]) == (
        ev["runner_up"], ev["margin"], ev["flat"], ev["ambiguous"]
    )  # fmt: skip
    json.dumps(result, allow_nan=False)
    # and the report shows the table of criteria, the runner-up and the confidence
    report = format_report(result)
    assert "Cluster-count criteria" in report and " *stability" in report
    assert "Recommendation: k = 4 by stability; runner-up k = " in report


def test_report_warns_when_the_choice_is_ambiguous() -> None:
    from tests.test_selection import make_dataset

    # Given two pairs of blobs 4 apart, the pairs 10 apart: 2 clusters (the pairs) and 3
    # explain the distance matrix about equally well (disparity 0.190 vs 0.195)
    rng = np.random.default_rng(0)
    centres = np.array([[0.0, 0.0], [4.0, 0.0], [10.0, 0.0], [14.0, 0.0]])
    x = np.concatenate([c + 0.01 * rng.normal(size=(40, 2)) for c in centres])
    result = analyze_dataset(
        make_dataset(x), AnalysisConfig(k_max=8, pca_samples=0, criterion="argmin")
    )
    ev = result["evidence"]
    assert ev["k"] == 2 and ev["ambiguous"] and ev["runner_up"] == 3
    assert "Warning: ambiguous: k=3 scores within" in format_report(result)
    assert "(confidence low)" in format_report(result)


def test_latents_auto_uses_the_configured_default_criterion() -> None:
    # One source of truth: AnalysisConfig's default criterion is DEFAULT_CRITERION, and
    # choose_latents (ilpo run --latents auto) uses it
    assert AnalysisConfig().criterion == kc.DEFAULT_CRITERION
    x = simplex_blobs(3, 30, seed=3)
    choice = choose_latents(x, config=AnalysisConfig(k_max=8))
    assert choice.criterion == kc.DEFAULT_CRITERION and choice.k == 3
    assert choose_latents(x, config=AnalysisConfig(k_max=8, criterion="gap")).criterion == "gap"


# ------------------------------------------------------------------------- empirical


def sweep_of(returns: dict[int, list[float]], collapsed: set[int] = frozenset()) -> object:
    config = SweepConfig(
        env="CartPole-v1",
        methods=["ilpo-mp"],
        experts=["deterministic"],
        seeds=len(next(iter(returns.values()))),
        remaps=1,
        latents={"ilpo-mp": sorted(returns)},
    )
    members = []
    for group in config.groups():
        for seed, value in enumerate(returns[group.latents]):  # type: ignore[index]
            members.append(
                MemberRecord(
                    group=group.key, method="ilpo-mp", expert="deterministic", seed=seed,
                    status="succeeded", latents=group.latents, final_return=value,
                    final_returns=[value], expert_return=500.0, random_return=20.0,
                )
            )  # fmt: skip
    return aggregate(config, members)


def test_empirical_choice_is_the_best_mean_return() -> None:
    summary = sweep_of({2: [100.0, 120.0], 4: [400.0, 380.0], 8: [390.0, 395.0]})
    choice = choice_from_sweep(summary)  # type: ignore[arg-type]
    assert (choice.k, choice.runner_up, choice.better) == (8, 4, "higher")
    assert choice.ambiguous  # 392.5 vs 390: within 5% of the range of the means


def test_empirical_config_parses_candidates_and_says_it_acts() -> None:
    assert EmpiricalKConfig(candidates="12, 4,4").candidates == [4, 12]
    sweep = EmpiricalKConfig(env="Acrobot-v1", candidates=[3, 19]).sweep_config()
    assert sweep.latents == {"ilpo-mp": [3, 19]} and sweep.methods == ["ilpo-mp"]
    from ilpo.diagnostics import kempirical

    assert "interacts with the environment" in (kempirical.__doc__ or "")


# ------------------------------------------------------------------- regret tables


def test_regret_and_the_winner_on_a_constructed_table(tmp_path: Path) -> None:
    import experiments.k_selection as ks

    # Given a measured return-vs-k of k = 2, 4, 8 (best 4) on CartPole (expert - random = 480)
    table = ks.measured(sweep_of({2: [100.0, 120.0], 4: [400.0, 380.0], 8: [200.0, 220.0]}))  # type: ignore[arg-type]
    assert sorted(table) == [2, 4, 8] and table[4]["mean"] == 390.0
    grid = [2, 4, 8]
    # When a criterion picks a measured k, its regret is best - mean there
    r = ks.regret_at(8, table, 480.0, grid)
    assert r["regret"] == pytest.approx(180.0) and r["normalized_regret"] == pytest.approx(0.375)
    assert r["note"] is None and ks.regret_at(4, table, 480.0, grid)["regret"] == 0.0
    assert not r["within_noise"]  # 180 against a standard error of the difference of 14
    noisy = ks.measured(sweep_of({2: [100.0, 300.0], 4: [150.0, 290.0]}))  # type: ignore[arg-type]
    assert ks.regret_at(2, noisy, 480.0, [2, 4])["within_noise"]  # 20 against 2 x 122
    # and a k outside the grid is scored at the nearest grid k (ties: the smaller), said so
    r3 = ks.regret_at(3, table, 480.0, grid)
    assert r3["scored_at"] == 2 and "not in the grid" in r3["note"]
    assert ks.regret_at(6, table, 480.0, grid)["scored_at"] == 4
    # and a grid k still running is pending, not scored at a neighbour
    pending = ks.regret_at(16, table, 480.0, [*grid, 16])
    assert pending["regret"] is None and "not measured yet" in pending["note"]

    def entry(status: str, argmin: int, knee: int, rest: int) -> dict[str, object]:
        regrets = {n: ks.regret_at(rest, table, 480.0, grid) for n in kc.CRITERIA}
        regrets["argmin"] = ks.regret_at(argmin, table, 480.0, grid)
        regrets["knee"] = ks.regret_at(knee, table, 480.0, grid)
        return {"status": status, "regrets": regrets}

    # and the winner is the criterion with the least mean normalised regret: provisional
    # while no environment is complete
    report: dict[str, object] = {"entries": [entry("partial", 2, 4, 8), {"status": "pending"}]}
    ks.rank(report)
    assert (report["winner"], report["winner_basis"], report["measured_envs"]) == (
        "knee",
        "provisional",
        1,
    )
    assert report["mean_normalized_regret"]["argmin"] == pytest.approx(280.0 / 480.0)  # type: ignore[index]
    # and over the complete environments only, once there is one
    report = {"entries": [entry("partial", 2, 4, 8), entry("complete", 4, 2, 8)]}
    ks.rank(report)
    assert (report["winner"], report["winner_basis"]) == ("argmin", "complete")
    assert "**Winner: `argmin`** (least mean" in ks.winner_line(report)


def test_k_selection_script_on_partial_results(tmp_path: Path) -> None:
    import experiments.k_selection as ks

    # Given one finished k-grid sweep (CartPole) and none for the other environments
    results = tmp_path / "results"
    out = results / ks.SETUPS["as-written"].dirname("CartPole-v1", "deterministic", "quick")
    out.mkdir(parents=True)
    summary = sweep_of({2: [480.0, 470.0], 3: [300.0, 320.0], 4: [100.0, 90.0]})
    (out / "sweep.json").write_text(summary.model_dump_json())  # type: ignore[attr-defined]
    # and the criteria already computed on its dataset (the script's cache)
    ks_grid = list(range(2, 21))
    choices = {n: kc.argmin_k(ks_grid, [abs(k - 3) / 20 for k in ks_grid]) for n in kc.CRITERIA}
    cached = {"CartPole-v1:deterministic": {
        "key": "", "k": ks_grid, "choices": {n: c.model_dump() for n, c in choices.items()},
    }}  # fmt: skip
    name = ks.cached_dataset_path(ks.dataset_config("CartPole-v1", "deterministic"))
    cached["CartPole-v1:deterministic"]["key"] = f"{name.name}:{ks.CODE}:2-20"
    docs = tmp_path / "analysis.md"
    docs.write_text("# Analysis\n\nintro\n")
    prior = tmp_path / "k-selection.json"
    prior.write_text(json.dumps({"entries": [
        {"env": "CartPole-v1", "expert": "deterministic",
         "criteria": cached["CartPole-v1:deterministic"]}]}))  # fmt: skip
    asset = tmp_path / "return_vs_k.json"
    # When the script runs
    argv = ["--results", str(results), "--json", str(prior), "--docs", str(docs)]
    assert ks.main([*argv, "--asset", str(asset)]) == 0
    # Then the docs hold the marked section with the return table, the regrets and the pending
    text = docs.read_text()
    assert text.startswith("# Analysis\n\nintro\n") and text.count(ks.BEGIN) == 1
    assert "| 2 | 2 | **475.0 ± 7.1** | 0 | number of actions, paper Table 2 |" in text
    assert "Pending (no results yet): LunarLander-v3 deterministic, ilpo/Pong-v0 " in text
    assert "| **argmin** | 3: 165.0 / 0.34 |" in text  # all chose 3: the tie goes to argmin
    assert "**Winner: `argmin`**" in text  # every grid k of CartPole is measured: complete
    # and rerunning replaces the section instead of appending a second one
    assert ks.main([*argv, "--asset", str(asset)]) == 0
    assert docs.read_text().count(ks.BEGIN) == 1
    # and the asset is the table the analysis page reads
    table = ReturnVsKTable.model_validate_json(asset.read_text())
    (entry,) = table.entries
    assert [p.k for p in entry.points] == [2, 3, 4] and entry.paper_k == 2
    assert entry.selected_k == 3 and "3 seeds x 5 remaps" in entry.protocol


def test_ilpo_analyze_prints_the_evidence(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from ilpo.cli import main
    from tests.test_selection import write_dataset

    # Given a dataset of 3 blobs
    path = write_dataset(tmp_path / "d.npz", simplex_blobs(3, 30, seed=5))
    # When `ilpo analyze` runs with the knee criterion
    argv = ["analyze", str(path), "--out", str(tmp_path / "out"), "--k-max", "8"]
    assert main([*argv, "--criterion", "knee", "--pca-samples", "0"]) == 0
    out = capsys.readouterr().out
    # Then it prints every criterion, marks the configured one and states the evidence
    assert " *knee" in out and "calinski_harabasz" in out
    assert "Recommendation: k = 3 by knee; runner-up k = " in out and "(confidence high)" in out
    assert "Chosen number of latent actions: 3 (knee (kneedle)" in out
    stored = json.loads((tmp_path / "out" / "analysis.json").read_text())
    assert stored["config"]["criterion"] == "knee"
    # and an unknown criterion is a usage error naming the choices
    with pytest.raises(SystemExit):
        main([*argv, "--criterion", "elbow"])
    assert "invalid choice: 'elbow'" in capsys.readouterr().err


def test_the_analysis_module_imports_without_sklearn() -> None:
    # The server imports ilpo.diagnostics.selection to validate analysis options: the criteria
    # import scikit-learn only when they run (it doubled the import time on a busy machine).
    import subprocess
    import sys

    code = "import sys, ilpo.diagnostics.selection; print('sklearn' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


@pytest.mark.parametrize("setup", ["as-written", "favoured"])
def test_the_docs_section_is_what_the_committed_evidence_renders(setup: str) -> None:
    import experiments.k_selection as ks

    # docs/analysis.md's generated section must be the committed json's tables (a rerun on a
    # machine without the datasets once blanked the criteria columns while the json kept them)
    repo = Path(__file__).resolve().parents[1]
    name = "k-selection.json" if setup == "as-written" else f"k-selection-{setup}.json"
    report = json.loads((repo / "experiments" / "results" / name).read_text())
    assert report.get("setup", "as-written") == setup
    assert ks.markdown(report, ks.SETUPS[setup]) in (repo / "docs" / "analysis.md").read_text()
    if setup == "as-written":  # every environment's criteria are there
        assert all((e.get("criteria") or {}).get("choices") for e in report["entries"])

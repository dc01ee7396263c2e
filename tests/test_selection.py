"""Ward mode prior (ilpo.priors) and the expert-data analysis (ilpo.diagnostics.selection)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from pydantic import ValidationError
from scipy.cluster.hierarchy import fcluster, linkage
from sklearn.cluster import AgglomerativeClustering

from ilpo.config import describe_fields
from ilpo.data.datasets import Dataset, DatasetError, DatasetMetadata, Transitions, save_dataset
from ilpo.diagnostics.selection import (
    AnalysisConfig,
    analyze_dataset,
    clusterability,
    format_report,
    run_analysis,
    select_latents,
    sweep_disparities,
)
from ilpo.priors import Dendrogram, cluster_labels


def same_partition(a: np.ndarray, b: np.ndarray) -> bool:
    """True when a and b group the samples identically (labels may be renamed)."""
    pairs = np.unique(np.stack([a, b]), axis=1)
    return pairs.shape[1] == np.unique(a).size == np.unique(b).size


def blobs(k: int, per: int, seed: int = 0, spread: float = 0.05) -> np.ndarray:
    """k tight blobs of transitions at the vertices of a rotated, shifted regular simplex.

    Equal gaps between all blobs make the k-partition explain the distance matrix exactly:
    the obvious case of the selection criterion (unequal gaps favour merging the nearer blobs).
    """
    rng = np.random.default_rng(seed)
    rotation, _ = np.linalg.qr(rng.normal(size=(k, k)))
    centres = 10.0 * rotation + rng.normal(size=k)
    x = np.concatenate([c + spread * rng.normal(size=(per, k)) for c in centres])
    return x[rng.permutation(len(x))]


def make_dataset(deltas: np.ndarray, actions: np.ndarray | None = None, seed: int = 0) -> Dataset:
    rng = np.random.default_rng(seed)
    n, d = deltas.shape
    states = rng.normal(size=(n, d)).astype(np.float32)
    next_states = (states + deltas).astype(np.float32)
    meta = DatasetMetadata(
        env_id=None,
        size=n,
        obs_shape=(d,),
        n_episodes=1,
        has_actions=actions is not None,
        n_actions=None if actions is None else int(actions.max()) + 1,
        source="test",
    )
    return Dataset(Transitions(states, next_states, np.zeros(n, np.int32)), meta, actions)


def write_dataset(path: Path, deltas: np.ndarray, actions: np.ndarray | None = None) -> Path:
    return save_dataset(make_dataset(deltas, actions), path)


def blob_dataset(k: int = 4, per: int = 60) -> tuple[np.ndarray, np.ndarray]:
    deltas = blobs(k, per)
    # the "expert actions": which blob a transition came from, as Ward will find it
    return deltas, Dendrogram(deltas).cut(k)


# ----------------------------------------------------------------------------- dendrogram


def test_cuts_are_scipy_and_sklearn_ward_partitions() -> None:
    # Given random (tie-free) data
    x = np.random.default_rng(0).normal(size=(300, 4))
    tree = Dendrogram(x)
    scipy_tree = linkage(x, method="ward")
    for k in range(2, 11):
        # When the dendrogram is cut at k
        ours = tree.cut(k)
        # Then it is scipy's maxclust partition and sklearn's Ward clustering, relabelled
        assert same_partition(ours, fcluster(scipy_tree, k, criterion="maxclust"))
        sk = AgglomerativeClustering(n_clusters=k, linkage="ward").fit_predict(x)
        assert same_partition(ours, sk)


def test_cuts_are_deterministic_nested_and_numbered_by_first_occurrence() -> None:
    # Given a dendrogram
    x = np.random.default_rng(1).normal(size=(500, 3))
    tree = Dendrogram(x)
    # When many cuts are taken at once
    many = tree.cuts(range(2, 21))
    for k, labels in many.items():
        # Then each equals the single cut, has labels 0..k-1 in order of first occurrence
        assert np.array_equal(labels, tree.cut(k))
        assert labels.dtype == np.int64 and set(np.unique(labels)) == set(range(k))
        _, first = np.unique(labels, return_index=True)
        assert np.all(np.diff(first) > 0)
        # and the cut at k+1 splits exactly one cluster of the cut at k
        if k < 20:
            finer = many[k + 1]
            assert same_partition(np.stack([labels, finer]).T @ [1000, 1], finer)
    # and a second build gives the same labels
    assert np.array_equal(Dendrogram(x).cut(7), many[7])


def test_cluster_labels_finds_blobs() -> None:
    # Given 5 well-separated blobs / When clustered at k=5 / Then each blob is one cluster
    rng = np.random.default_rng(3)
    centres = rng.normal(size=(5, 2)) * 20
    truth = rng.integers(0, 5, size=400)
    x = centres[truth] + rng.normal(size=(400, 2)) * 0.1
    assert same_partition(cluster_labels(x, 5), truth)


@pytest.mark.parametrize(
    ("data", "k", "match"),
    [
        (np.zeros((10, 2)), 1, "below 2"),
        (np.zeros((10, 2)), 11, "exceeds the 10 samples"),
        (np.array([[0.0, 1.0], [np.nan, 0.0], [1.0, 1.0]]), 2, "NaN"),
        (np.array([[0.0, 1.0], [np.inf, 0.0], [1.0, 1.0]]), 2, "infinite"),
        (np.zeros((10, 2)), 2.5, "integer"),
    ],
)
def test_cluster_labels_rejects_bad_input(data: np.ndarray, k: float, match: str) -> None:
    # Given bad data or k / When clustering / Then a clear ValueError
    with pytest.raises(ValueError, match=match):
        cluster_labels(data, k)  # type: ignore[arg-type]


# ------------------------------------------------------------------------------ selection


@pytest.mark.parametrize("k", [3, 4, 7])
def test_selection_picks_the_number_of_blobs(k: int) -> None:
    # Given transitions in k well-separated blobs
    deltas = blobs(k, 80, seed=k)
    # When the sweep runs over 2..12 / Then the argmin is k, and the data counts as clusterable
    sweep = sweep_disparities(deltas, 2, 12)
    assert sweep.chosen_k == k
    assert select_latents(deltas, 2, 12) == k
    assert clusterability(sweep.ks, sweep.transitions_vs_clusters)["clusterable"]


def test_clusterability_flags_structureless_transitions() -> None:
    # Given transitions that are isotropic noise (no modes at all) in 32 dimensions
    noise = np.random.default_rng(0).normal(size=(1500, 32))
    # When the sweep runs
    sweep = sweep_disparities(noise, 2, 20)
    verdict = clusterability(sweep.ks, sweep.transitions_vs_clusters, threshold=0.9)
    # Then the disparity stays near 1 and plain ILPO is recommended
    assert min(sweep.transitions_vs_clusters) >= 0.9
    assert not verdict["clusterable"] and verdict["recommendation"] == "ilpo"
    assert "unlikely to help" in verdict["message"]


def test_sweep_needs_enough_transitions_and_a_valid_range() -> None:
    deltas = blobs(2, 10)  # 20 transitions
    # Given fewer than k_max + 1 transitions / Then a clear error
    with pytest.raises(ValueError, match=r"too few .* need at least 21"):
        sweep_disparities(deltas, 2, 20)
    with pytest.raises(ValueError, match="above k_max"):
        sweep_disparities(deltas, 5, 4)
    with pytest.raises(ValueError, match="at least 2 clusters"):
        sweep_disparities(deltas, 1, 5)
    # and a k outside the sweep is refused when asking for its labels
    with pytest.raises(ValueError, match="outside the sweep"):
        sweep_disparities(deltas, 2, 5).labels(6)


def test_analysis_config_validates_the_range_and_documents_fields() -> None:
    with pytest.raises(ValidationError):
        AnalysisConfig(k_min=1)
    with pytest.raises(ValidationError, match="above k_max"):
        AnalysisConfig(k_min=10, k_max=5)
    with pytest.raises(ValidationError):
        AnalysisConfig(unknown=1)  # type: ignore[call-arg]
    help_text = describe_fields(AnalysisConfig)
    assert all(help_text[name] for name in AnalysisConfig.model_fields)


# ------------------------------------------------------------------------------- analysis


def test_run_analysis_writes_json_and_report(tmp_path: Path) -> None:
    # Given a dataset file with actions
    deltas, actions = blob_dataset(4, 60)
    path = write_dataset(tmp_path / "d.npz", deltas, actions)
    out = tmp_path / "out"
    config = AnalysisConfig(k_max=10, heatmap_samples=30, pca_samples=100)
    # When analysed
    result = run_analysis(path, out, config)
    # Then the files hold the result, with Table 1, the curves, the verdict and the figures
    stored = json.loads((out / "analysis.json").read_text())
    assert stored == json.loads(json.dumps(result))
    assert sorted(p.name for p in out.iterdir()) == ["analysis.json", "report.txt"]
    assert not list(tmp_path.glob(".out.tmp-*"))
    sel = stored["selection"]
    assert sel["k"] == list(range(2, 11)) and sel["chosen_k"] == 4
    assert len(sel["transitions_vs_clusters"]) == len(sel["clusters_vs_actions"]) == 9
    assert abs(sel["clusters_vs_actions"][2]) < 1e-9  # k=4 clusters are the actions
    assert stored["table1"]["transition_action"] < 0.1
    assert stored["clusterability"]["clusterable"]
    heat = stored["figures"]["distance_matrices"]
    assert np.array(heat["states"]).shape == np.array(heat["actions"]).shape == (30, 30)
    pca = stored["figures"]["pca"]
    assert len(pca["x"]) == len(pca["clusters"]) == len(pca["actions"]) == 100
    assert pca["k"] == 4
    report = (out / "report.txt").read_text()
    assert "Chosen number of latent actions: 4" in report and report == format_report(result) + "\n"


def test_analysis_without_actions_skips_action_parts_with_a_note(tmp_path: Path) -> None:
    # Given a dataset without ground-truth actions
    path = write_dataset(tmp_path / "d.npz", blobs(3, 40))
    # When analysed
    result = run_analysis(path, tmp_path / "out", AnalysisConfig(k_max=8))
    # Then Table 1 and clusters-vs-actions are skipped, and the result says why
    assert result["table1"] is None and result["selection"]["clusters_vs_actions"] is None
    assert result["selection"]["chosen_k"] == 3
    assert any("no ground-truth actions" in note for note in result["notes"])
    assert result["figures"]["distance_matrices"]["actions"] is None
    assert "no ground-truth actions" in format_report(result)


def test_analysis_is_deterministic() -> None:
    deltas, actions = blob_dataset(3, 50)
    config = AnalysisConfig(k_max=8, max_samples=120, pca_samples=50)
    first = analyze_dataset(make_dataset(deltas, actions), config)
    second = analyze_dataset(make_dataset(deltas, actions), config)
    first.pop("timings_s"), second.pop("timings_s")
    assert first == second and first["dataset"]["samples"] == 120


@pytest.mark.parametrize("existing", [False, True])
def test_nothing_is_written_when_the_analysis_fails(tmp_path: Path, existing: bool) -> None:
    # Given too few transitions for k_max=20 (and maybe an out dir from an earlier run)
    path = write_dataset(tmp_path / "small.npz", blobs(2, 8))
    out = tmp_path / "out"
    if existing:
        out.mkdir()
        (out / "analysis.json").write_text("earlier")
    # When / Then the analysis fails with a clear message
    with pytest.raises(ValueError, match="16 transitions are too few"):
        run_analysis(path, out, AnalysisConfig())
    # and the out dir is as it was, with no temporary leftovers next to it
    if existing:
        assert [p.name for p in out.iterdir()] == ["analysis.json"]
        assert (out / "analysis.json").read_text() == "earlier"
    else:
        assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        ["small.npz", *(["out"] if existing else [])]
    )


def test_nan_dataset_is_refused_by_the_loader_and_nothing_is_written(tmp_path: Path) -> None:
    # Given a file whose transitions hold a NaN
    deltas = blobs(3, 20)
    deltas[5, 1] = np.nan
    path = write_dataset(tmp_path / "nan.npz", deltas)
    # When / Then the loader's DatasetError (a ValueError) surfaces, and no out dir appears
    with pytest.raises(DatasetError, match="NaN"):
        run_analysis(path, tmp_path / "out", AnalysisConfig(k_max=5))
    assert not (tmp_path / "out").exists()


def test_out_dir_that_is_a_file_is_refused(tmp_path: Path) -> None:
    path = write_dataset(tmp_path / "d.npz", blobs(3, 20))
    (tmp_path / "out").write_text("not a directory")
    with pytest.raises(ValueError, match="not a directory"):
        run_analysis(path, tmp_path / "out", AnalysisConfig(k_max=5))


def test_the_verdict_names_the_criterion_that_chose_k_and_its_confidence() -> None:
    # issue 29 (2): "disparity 0.277 at k=3 is below 0.9; ... with 19 latent actions" read as
    # one argument; the deciding criterion and its low confidence went unsaid
    from ilpo.diagnostics.kcriteria import KChoice

    ks = list(range(2, 21))
    curve = [0.5, 0.277] + [0.3 + 0.01 * i for i in range(len(ks) - 2)]
    evidence = KChoice(
        criterion="calinski_harabasz", description="", k=19, runner_up=4, ks=ks,
        scores=[1.0] * len(ks), better="higher", margin=0.02, flat=False, ambiguous=True,
    )  # fmt: skip
    verdict = clusterability(ks, curve, 0.9, 19, evidence)
    assert verdict["clusterable"] and verdict["best_k"] == 19
    assert verdict["confidence"] == "low" and verdict["criterion"] == "calinski_harabasz"
    assert verdict["min_disparity_k"] == 3
    message = verdict["message"]
    assert "the Calinski-Harabasz index chooses k=19 with low confidence" in message
    assert "runner-up k=4" in message and "(at k=3)" in message
    confident = clusterability(ks, curve, 0.9, 3, evidence.model_copy(update={
        "criterion": "argmin", "k": 3, "ambiguous": False, "margin": 0.4}))  # fmt: skip
    assert confident["confidence"] == "high" and "low confidence" not in confident["message"]
    assert "the lowest transitions-vs-clusters disparity chooses k=3" in confident["message"]

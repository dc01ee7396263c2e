"""The fast analysis (issue 27) equals straightforward reference computations.

- Ward: ``ilpo.priors.ward.rnn_linkage`` (reciprocal nearest neighbours on a k-d tree) gives
  fastcluster's hierarchy: the same cuts, heights to rounding; near ties fall back to it.
- The passes: the grouped, deduplicated tiles of ``distance_products`` equal dense
  ``cdist(...) @ one-hot``; the curves and Table 1 equal ``scipy.spatial.procrustes`` on the
  dense matrices.
- The criteria: Calinski-Harabasz, silhouette and the adjusted Rand index equal
  scikit-learn's; ``analyze_dataset`` equals the previous implementation of the analysis
  kept here (scipy's dense disparities, scikit-learn's criteria) on the curves, Table 1,
  every criterion's scores and the chosen k.

Tolerance: 1e-12 (absolute for disparities, silhouettes and margins, which are at most 1;
relative for the products and Calinski-Harabasz indices). The adjusted Rand index and the
cuts are exact.
"""

from __future__ import annotations

import fastcluster
import numpy as np
import pytest
from scipy.spatial import procrustes
from scipy.spatial.distance import cdist
from sklearn.metrics import adjusted_rand_score, calinski_harabasz_score, silhouette_samples

from ilpo.data.datasets import Dataset, DatasetMetadata, Transitions
from ilpo.diagnostics import kcriteria as kc
from ilpo.diagnostics.procrustes import distance_products, inequality_matrix
from ilpo.diagnostics.selection import AnalysisConfig, analyze_dataset, sweep_disparities
from ilpo.priors import Dendrogram, ward

TOL = 1e-12


def cut(linkage: np.ndarray, n: int, k: int) -> np.ndarray:
    """Labels at k clusters of a linkage, as ``Dendrogram.cut`` reads them."""
    tree = Dendrogram.__new__(Dendrogram)
    tree.n, tree.linkage, tree._children = n, linkage, linkage[:, :2].astype(np.int64)
    return tree.cut(k)


def modes(n: int, d: int, seed: int, *, duplicates: int = 0) -> np.ndarray:
    """Transitions-like float32 data: a few modes of unequal spread, some exact copies."""
    rng = np.random.default_rng(seed)
    centres = rng.normal(size=(6, d)) * 3
    which = rng.integers(0, 6, size=n)
    x = centres[which] + rng.normal(size=(n, d)) * rng.uniform(0.05, 0.6, size=6)[which, None]
    if duplicates:
        x[rng.choice(n, duplicates, replace=False)] = x[rng.integers(0, 50, size=duplicates)]
    return x.astype(np.float32).astype(np.float64)


# ------------------------------------------------------------------------------------ Ward


@pytest.mark.parametrize(("n", "d", "dups"), [(3000, 2, 300), (2500, 8, 0), (2000, 5, 40)])
def test_rnn_ward_is_fastclusters_hierarchy(n: int, d: int, dups: int) -> None:
    # Given float32 data with modes (and exact copies of some points)
    x = modes(n, d, seed=n + d, duplicates=dups)
    # When the hierarchy is built by reciprocal-nearest-neighbour rounds and by fastcluster
    ours = ward.rnn_linkage(x)
    ref = fastcluster.linkage_vector(x, method="ward")
    # Then every cut is the same partition, and the heights agree to rounding
    for k in [*range(2, 41), 100, 500, n // 2]:
        assert np.array_equal(cut(ours, n, k), cut(ref, n, k)), k
    assert np.allclose(np.sort(ours[:, 2]), np.sort(ref[:, 2]), rtol=1e-12, atol=1e-15)
    # the same cluster sizes (copies may be chained in another order at height ~0)
    assert np.array_equal(np.sort(ours[ours[:, 2] > 1e-12, 3]), np.sort(ref[ref[:, 2] > 1e-12, 3]))


def test_near_ties_of_merged_clusters_fall_back_to_fastcluster(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    # Given a point whose nearest cluster (a pair merged first) and second nearest (a point)
    # differ in value in the 12th digit: not an exact tie, and not between original points
    # (the pair's centroid and value are this code's floats, not necessarily fastcluster's)
    x = modes(600, 3, seed=1)
    far = np.array([100.0, 0.0, 0.0])
    x[0] = far
    x[1] = far + np.array([1.0, 0.01, 0.0])
    x[2] = far + np.array([1.0, -0.01, 0.0])
    x[3] = far - np.array([np.sqrt(4 / 3 * (1 + 1e-12)), 0.0, 0.0])
    with pytest.raises(ward.NearTie):
        ward.rnn_linkage(x)
    # When ward_linkage meets it (the fast path on from 500 points here)
    monkeypatch.setattr(ward, "FAST_MIN", 500)
    # Then it returns fastcluster's own linkage
    assert np.array_equal(ward.ward_linkage(x), fastcluster.linkage_vector(x, method="ward"))


def test_near_ties_of_original_points_are_fastclusters_decision() -> None:
    # Given a point whose two nearest points differ in distance in the 13th digit (the kind
    # of near tie standardised float32 data hold): both algorithms compare the same floats
    x = modes(600, 3, seed=1)
    x[:3] = [[100.0, 0, 0], [101.0, 0, 0], [100.0, 1.0 + 1e-13, 0]]
    ours = ward.rnn_linkage(x)
    ref = fastcluster.linkage_vector(x, method="ward")
    assert all(np.array_equal(cut(ours, 600, k), cut(ref, 600, k)) for k in range(2, 300))


def test_dendrogram_uses_the_fast_path_from_fast_min(monkeypatch: pytest.MonkeyPatch) -> None:
    # Given data above the (lowered) size from which the rounds are used
    x = modes(1200, 4, seed=3, duplicates=30)
    calls = []
    real = ward.rnn_linkage

    def spy(points: np.ndarray) -> np.ndarray:
        calls.append(points.shape)
        return real(points)

    monkeypatch.setattr(ward, "FAST_MIN", 1000)
    monkeypatch.setattr(ward, "rnn_linkage", spy)
    # When the mode prior's dendrogram is built
    tree = Dendrogram(x)
    # Then it came from the rounds, and cuts as fastcluster's tree does
    assert calls == [(1200, 4)]
    ref = fastcluster.linkage_vector(x, method="ward")
    assert all(np.array_equal(tree.cut(k), cut(ref, 1200, k)) for k in range(2, 30))


# ------------------------------------------------------------------------------ the passes


def test_grouped_pass_equals_dense_products() -> None:
    # Given points with exact copies (within one group) and two label sets
    rng = np.random.default_rng(4)
    x = modes(1500, 3, seed=4)
    fine = rng.integers(0, 7, size=1500)
    actions = rng.integers(0, 3, size=1500)
    x[:40], fine[:40], actions[:40] = x[0], 2, 1  # 40 copies of one point in one group
    # When the pass runs with small tiles (several runs per tile, edge tiles)
    prod = distance_products(x, [fine, actions], block_size=96)
    # Then it is A @ one-hot(labels) of the dense distance matrix (copies at exactly 0)
    dense = cdist(x, x)
    for lab, ours in zip([fine, actions], prod.products, strict=True):
        ref = dense @ np.eye(lab.max() + 1)[lab]
        assert np.max(np.abs(ours - ref)) <= TOL * np.max(np.abs(ref))
    assert np.max(np.abs(prod.row_sums - dense.sum(axis=1))) <= TOL * dense.sum(axis=1).max()


def test_copies_in_different_groups_keep_the_gram_accuracy() -> None:
    # Given copies of points spread over groups (not merged: their distances come from the
    # Gram identity, whose rounding leaves up to ~1e-8 |x| where points coincide)
    rng = np.random.default_rng(5)
    x = modes(1200, 3, seed=5, duplicates=300)
    labels = rng.integers(0, 5, size=1200)
    prod = distance_products(x, [labels], block_size=128)
    ref = cdist(x, x) @ np.eye(5)[labels]
    # Then the products are as accurate as the Gram path always was (tests/test_procrustes)
    assert np.max(np.abs(prod.products[0] - ref)) <= 1e-9 * np.max(ref)


def scipy_disparity(a: np.ndarray, b: np.ndarray) -> float:
    return float(procrustes(a, b)[2])


def test_curves_and_table1_equal_dense_scipy() -> None:
    # Given a small dataset: states, transitions, actions
    rng = np.random.default_rng(5)
    deltas = modes(300, 3, seed=5)
    states = rng.normal(size=(300, 4))
    actions = rng.integers(0, 3, size=300)
    # When the sweep runs (grouped passes, one QR for all cuts)
    sweep = sweep_disparities(deltas, 2, 12, states=states, actions=actions, block_size=64)
    # Then every curve and Table 1 equal scipy on the dense matrices
    dt, ds, da = cdist(deltas, deltas), cdist(states, states), inequality_matrix(actions)
    for i, k in enumerate(sweep.ks):
        lab = inequality_matrix(sweep.labels(k))
        assert abs(sweep.transitions_vs_clusters[i] - scipy_disparity(dt, lab)) < TOL
        assert sweep.states_vs_clusters is not None and sweep.clusters_vs_actions is not None
        assert abs(sweep.states_vs_clusters[i] - scipy_disparity(ds, lab)) < TOL
        assert abs(sweep.clusters_vs_actions[i] - scipy_disparity(lab, da)) < TOL
    assert sweep.transition_action is not None and sweep.state_action is not None
    assert abs(sweep.transition_action - scipy_disparity(dt, da)) < TOL
    assert abs(sweep.state_action - scipy_disparity(ds, da)) < TOL


# ------------------------------------------------------------------------------ criteria


def test_criteria_scores_equal_scikit_learns() -> None:
    x = modes(800, 4, seed=6)
    fine, maps = Dendrogram(x).nested_cuts(15)
    parts = [maps[k][fine] for k in range(2, 16)]
    # Calinski-Harabasz from the finest cut's statistics, and directly for non-nested labels
    other = np.random.default_rng(6).integers(0, 4, size=800)
    ours = kc.calinski_harabasz_scores(x, [*parts, other])
    ref = [calinski_harabasz_score(x, lab) for lab in [*parts, other]]
    assert np.allclose(ours, ref, rtol=TOL, atol=0)
    # silhouette samples on a precomputed matrix, clusters of one included
    sub = x[:300]
    dist = cdist(sub, sub)
    for lab in [parts[3][:300], np.r_[np.zeros(299, int), 1]]:
        assert np.allclose(
            kc.silhouette_samples(dist, lab),
            silhouette_samples(dist, lab, metric="precomputed"),
            rtol=0,
            atol=TOL,
        )
    # the adjusted Rand index: the same float
    rng = np.random.default_rng(7)
    for a, b in [(parts[5], parts[7]), (rng.integers(0, 5, 500), rng.integers(0, 3, 500))]:
        assert kc.adjusted_rand_index(a, b) == adjusted_rand_score(a, b)
    assert kc.adjusted_rand_index(parts[2], parts[2]) == 1.0


# -------------------------------------------------------- the analysis vs the old one


def previous_analysis(states: np.ndarray, deltas: np.ndarray, actions: np.ndarray) -> dict:
    """Today's analysis before issue 27, written out: fastcluster, scipy's dense disparities,
    scikit-learn's criteria (the curve criteria are pure functions of the curve)."""
    n = len(deltas)
    tree = fastcluster.linkage_vector(deltas, method="ward")
    ks = list(range(2, 21))
    labels = {k: cut(tree, n, k) for k in ks}
    dt, ds, da = cdist(deltas, deltas), cdist(states, states), inequality_matrix(actions)
    trans = [scipy_disparity(dt, inequality_matrix(labels[k])) for k in ks]
    curves = {
        "transitions_vs_clusters": trans,
        "states_vs_clusters": [scipy_disparity(ds, inequality_matrix(labels[k])) for k in ks],
        "clusters_vs_actions": [scipy_disparity(inequality_matrix(labels[k]), da) for k in ks],
    }
    table1 = {"state_action": scipy_disparity(ds, da), "transition_action": scipy_disparity(dt, da)}
    ch = [calinski_harabasz_score(deltas, labels[k]) for k in ks]
    idx = kc._subset(n, kc.SILHOUETTE_SAMPLES, np.random.default_rng(0))
    sub = deltas[idx]
    sq = (sub**2).sum(axis=1)
    dist = np.sqrt(np.clip(sq[:, None] + sq[None, :] - 2 * sub @ sub.T, 0.0, None))
    np.fill_diagonal(dist, 0.0)
    sil = [float(silhouette_samples(dist, labels[k][idx], metric="precomputed").mean()) for k in ks]
    scores = {
        "calinski_harabasz": kc.choice_from_scores(
            "calinski_harabasz", ks, ch, "higher", 0.05 * float(np.abs(ch).max())
        ),
        "silhouette": kc.choice_from_scores("silhouette", ks, sil, "higher", 0.02),
        **{
            name: kc.curve_choice(name, ks, trans) for name in ("argmin", "first_local_min", "knee")
        },
    }
    return {"curves": curves, "table1": table1, "choices": scores}


def test_analysis_equals_the_previous_implementation() -> None:
    # Given a small dataset with actions
    rng = np.random.default_rng(8)
    deltas = modes(250, 3, seed=8)
    states = rng.normal(size=(250, 3)).astype(np.float32)
    actions = rng.integers(0, 3, size=250)
    meta = DatasetMetadata(env_id=None, size=250, obs_shape=(3,), n_episodes=1,
                           has_actions=True, n_actions=3, source="test")  # fmt: skip
    data = Dataset(Transitions(states, states + deltas.astype(np.float32), np.zeros(250, np.int32)),
                   meta, actions)  # fmt: skip
    # When the analysis runs, and the previous implementation on the same points
    result = analyze_dataset(data, AnalysisConfig(heatmap_samples=0, pca_samples=0, block_size=64))
    points = data.transitions
    ref = previous_analysis(
        points.states.astype(np.float64), points.deltas.astype(np.float64), actions
    )
    # Then the curves, Table 1, every criterion's scores and choice are the same
    sel = result["selection"]
    for key, curve in ref["curves"].items():
        assert np.allclose(sel[key], curve, rtol=0, atol=TOL), key
    for key, value in ref["table1"].items():
        assert abs(result["table1"][key] - value) < TOL, key
    for name, choice in ref["choices"].items():
        ours = result["criteria"][name]
        assert ours["k"] == choice.k and ours["runner_up"] == choice.runner_up, name
        assert np.allclose(ours["scores"], choice.scores, rtol=TOL, atol=TOL), name
        assert abs(ours["margin"] - choice.margin) < 1e-9, name
    assert sel["chosen_k"] == ref["choices"][sel["criterion_name"]].k

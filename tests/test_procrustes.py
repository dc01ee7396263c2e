"""Procrustes disparity: the fast low-rank path must equal scipy.spatial.procrustes to 1e-9."""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest
from scipy.spatial import procrustes
from scipy.spatial.distance import cdist
from threadpoolctl import threadpool_limits

from ilpo.diagnostics.procrustes import (
    DENSE_LIMIT,
    disparity,
    distance_label_disparity,
    distance_matrix,
    distance_products,
    inequality_matrix,
    label_label_disparity,
    procrustes_disparity,
)
from ilpo.priors import Dendrogram

TOL = 1e-9


def scipy_disparity(a: np.ndarray, b: np.ndarray) -> float:
    # One BLAS thread: scipy's n x n SVD stalls badly with threads on a busy 2-core machine.
    with threadpool_limits(limits=1, user_api="blas"):
        return float(procrustes(a, b)[2])


def random_points(n: int, d: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    scales = rng.uniform(0.1, 10.0, size=d)  # anisotropic and off-centre, like real states
    return rng.normal(size=(n, d)) * scales + rng.normal(size=d) * 5


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory):
    """A real CartPole recording from the shipped expert (1,500 transitions, seconds)."""
    from ilpo.config import DatasetConfig
    from ilpo.data.datasets import get_dataset

    root = tmp_path_factory.mktemp("data")
    dataset, _, _ = get_dataset(DatasetConfig(env="CartPole-v1", size=1500, seed=3), root=root)
    return dataset


# ------------------------------------------------------------------------------- dense path


@pytest.mark.parametrize("n", [50, 300])
def test_dense_distances_vs_distances_equals_scipy(n: int) -> None:
    # Given two point sets of the same items in different spaces
    a, b = random_points(n, 4, seed=n), random_points(n, 7, seed=n + 1)
    # When both disparities are computed from their distance matrices
    ours = disparity(a, b)
    ref = scipy_disparity(cdist(a, a), cdist(b, b))
    # Then the dense path is scipy's number, and the matrix form agrees
    assert abs(ours - ref) < TOL
    assert abs(procrustes_disparity(distance_matrix(a), distance_matrix(b)) - ref) < TOL


def test_dense_path_refuses_large_points_vs_points() -> None:
    # Given more points than the O(n^3) dense path accepts
    pts = np.zeros((DENSE_LIMIT + 1, 1))
    # When / Then points vs points is refused with the reason
    with pytest.raises(ValueError, match="dense"):
        disparity(pts, pts)


# --------------------------------------------------------------------------- low-rank path


@pytest.mark.parametrize(
    ("n", "k", "block"),
    # n = 2000 against scipy takes ~30 s on 2 cores: a slow test; 500 covers several blocks.
    [(50, 3, 7), (500, 4, 64), pytest.param(2000, 3, 256, marks=pytest.mark.slow)],
)
def test_distances_vs_labels_equals_scipy(n: int, k: int, block: int) -> None:
    # Given random points and labels, and tiles that do not divide n
    pts = random_points(n, 5, seed=k)
    labels = np.random.default_rng(n).integers(0, k, size=n)
    # When the fast path runs
    fast = distance_label_disparity(pts, labels, block_size=block)
    # Then it equals scipy on the dense matrices
    ref = scipy_disparity(cdist(pts, pts), inequality_matrix(labels))
    assert abs(fast - ref) < TOL


@pytest.mark.parametrize("n", [50, 500])
def test_labels_vs_labels_equals_scipy(n: int) -> None:
    # Given two unrelated-but-correlated labelings
    rng = np.random.default_rng(n)
    a = rng.integers(0, 4, size=n)
    b = np.where(rng.random(n) < 0.7, a, rng.integers(0, 6, size=n))
    # When / Then the k_a x k_b algebra is scipy's dense result, and symmetric
    ref = scipy_disparity(inequality_matrix(a), inequality_matrix(b))
    assert abs(label_label_disparity(a, b) - ref) < TOL
    assert abs(label_label_disparity(b, a) - ref) < TOL
    assert abs(disparity(a, b, a_labels=True, b_labels=True) - ref) < TOL


def test_equality_matrix_gives_the_same_disparity_as_inequality() -> None:
    # Given the paper's action matrix (1 where equal) and ours (1 where different)
    pts = random_points(200, 3, seed=1)
    labels = np.random.default_rng(2).integers(0, 3, size=200)
    equal = 1.0 - inequality_matrix(labels)
    # When / Then centring and rotation remove the difference
    ref = scipy_disparity(cdist(pts, pts), equal)
    assert abs(distance_label_disparity(pts, labels) - ref) < TOL
    assert abs(disparity(labels, pts, a_labels=True) - ref) < TOL  # argument order is free


def test_one_pass_serves_every_cut_of_a_dendrogram() -> None:
    # Given the products of the finest cut (k = 8) and of a second label set
    pts = random_points(400, 3, seed=5)
    fine, maps = Dendrogram(pts).nested_cuts(8)
    other = np.random.default_rng(0).integers(0, 3, size=400)
    prod = distance_products(pts, [fine, other], block_size=100)
    dist = cdist(pts, pts)
    # When / Then every coarser cut, read from column sums, equals scipy on its own labels
    for k in range(2, 9):
        ref = scipy_disparity(dist, inequality_matrix(maps[k][fine]))
        assert abs(prod.disparity(0, maps[k]) - ref) < TOL
    assert abs(prod.disparity(1) - scipy_disparity(dist, inequality_matrix(other))) < TOL


def test_workers_and_block_size_do_not_change_the_result() -> None:
    # Given one problem
    pts = random_points(1000, 4, seed=9)
    labels = np.random.default_rng(9).integers(0, 5, size=1000)
    # When tiles and threads vary
    base = distance_label_disparity(pts, labels, block_size=256)
    # Then only rounding differs
    assert abs(distance_label_disparity(pts, labels, block_size=33, workers=2) - base) < 1e-12
    assert abs(distance_label_disparity(pts, labels, block_size=4096) - base) < 1e-12


def test_real_dataset_transitions_and_states_vs_actions_equal_scipy(recorded) -> None:
    # Given a real recording (states, transitions, the expert's actions)
    deltas = recorded.transitions.deltas[:1500]
    states = recorded.transitions.states
    actions = recorded.ground_truth_actions()
    # When / Then Table 1's two numbers equal scipy (transitions at n=1500, states at 1000)
    ref_t = scipy_disparity(distance_matrix(deltas), inequality_matrix(actions[:1500]))
    assert abs(distance_label_disparity(deltas, actions[:1500]) - ref_t) < TOL
    s, a = states[:1000], actions[:1000]
    ref_s = scipy_disparity(distance_matrix(s), inequality_matrix(a))
    assert abs(distance_label_disparity(s, a) - ref_s) < TOL


def test_real_dataset_clusters_equal_scipy(recorded) -> None:
    # Given Ward clusters of 1,000 real transitions
    deltas = recorded.transitions.deltas[:1000]
    actions = recorded.ground_truth_actions()[:1000]
    labels = Dendrogram(deltas).cut(5)
    # When / Then transitions-vs-clusters and clusters-vs-actions equal scipy
    clusters = inequality_matrix(labels)
    ref = scipy_disparity(distance_matrix(deltas), clusters)
    assert abs(distance_label_disparity(deltas, labels) - ref) < TOL
    ref_a = scipy_disparity(clusters, inequality_matrix(actions))
    assert abs(label_label_disparity(labels, actions) - ref_a) < TOL


def test_identical_structure_is_zero_and_unrelated_is_near_one() -> None:
    # Given labels and points that are exactly those labels' one-hot codes
    labels = np.repeat(np.arange(3), 40)
    onehot = np.eye(3)[labels]
    noise = np.random.default_rng(0).integers(0, 3, size=120)
    # When / Then same structure gives 0; an independent labeling gives nearly 1
    assert abs(distance_label_disparity(onehot, labels)) < 1e-12
    assert label_label_disparity(labels, noise) > 0.9


def test_no_n_by_n_matrix_is_allocated() -> None:
    # Given 20,000 points (an n x n float64 matrix would be 3.2 GB)
    pts = random_points(20_000, 4, seed=0)
    labels = np.random.default_rng(0).integers(0, 20, size=20_000)
    # When one pass runs under tracemalloc (numpy reports its buffers to it)
    tracemalloc.start()
    try:
        distance_products(pts, [labels])
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    # Then its peak stays at O(n k + block^2)
    assert peak < 64 * 2**20, f"peak {peak / 2**20:.0f} MiB"


@pytest.mark.parametrize(
    ("points", "labels", "match"),
    [
        (np.array([[0.0], [np.nan], [1.0]]), np.array([0, 1, 0]), "NaN"),
        (np.array([[0.0], [np.inf], [1.0]]), np.array([0, 1, 0]), "NaN or infinite"),
        (np.array([[0.0], [1.0], [2.0]]), np.array([0, 0, 0]), ">1 unique"),
        (np.array([[1.0], [1.0], [1.0]]), np.array([0, 1, 0]), ">1 unique"),
        (np.array([[0.0], [1.0], [2.0]]), np.array([0, 1]), "2 labels for 3"),
        (np.array([[0.0], [1.0], [2.0]]), np.array([0, -1, 1]), ">= 0"),
        (np.array([[0.0], [1.0], [2.0]]), np.array([0.0, 1.0, 0.0]), "integers"),
    ],
)
def test_bad_inputs_raise_clear_errors(points: np.ndarray, labels: np.ndarray, match: str) -> None:
    # Given invalid points or labels / When the disparity is asked for / Then a clear ValueError
    with pytest.raises(ValueError, match=match):
        distance_label_disparity(points, labels)


def test_no_spread_raises_like_scipy() -> None:
    # Given a constant labeling, scipy refuses; so do the label paths
    same = np.zeros(10, dtype=np.int64)
    with pytest.raises(ValueError, match=">1 unique"):
        procrustes(inequality_matrix(same), inequality_matrix(np.arange(10) % 2))
    with pytest.raises(ValueError, match=">1 unique"):
        label_label_disparity(same, np.arange(10) % 2)
    with pytest.raises(ValueError, match=">1 unique"):
        procrustes_disparity(inequality_matrix(same), inequality_matrix(np.arange(10) % 2))

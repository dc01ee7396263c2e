"""experiments/action_clusters.py (issue 27): the share of states whose nearest mode-prior
cluster depends on the action, and the environment's successors it is computed from."""

from __future__ import annotations

import gymnasium as gym
import numpy as np


def test_the_share_counts_states_where_an_action_changes_the_nearest_cluster() -> None:
    import experiments.action_clusters as ac

    # Given two clusters of deltas at -1 and +1 (1-D) and four states
    points = np.array([[-1.0], [-1.2], [1.0], [1.1]])
    labels = np.array([0, 0, 1, 1])
    states = np.zeros((4, 1))
    # and successors where two actions agree on states 0 and 1 and disagree on 2 and 3
    nexts = np.array([[[-1.0], [1.0], [-1.0], [0.8]], [[-0.9], [0.9], [1.0], [-0.7]]])

    def featurise(s: np.ndarray, s_next: np.ndarray) -> np.ndarray:
        return s_next - s

    # Then half the states have an action-dependent cluster
    assert ac.action_moves_cluster(states, nexts, labels, points, featurise) == 0.5
    # and one action alone never moves it
    assert ac.action_moves_cluster(states, nexts[:1], labels, points, featurise) == 0.0


def test_successors_are_the_environments_step_from_each_state() -> None:
    import experiments.action_clusters as ac

    env = gym.make("MountainCar-v0").unwrapped
    env.reset(seed=3)
    states = np.array([[-0.5, 0.0], [-1.2, -0.01], [0.3, 0.05]])
    nexts = ac.successors(states)
    assert nexts.shape == (3, 3, 2)
    for a in range(3):
        for i, s in enumerate(states):
            env.state = s.copy()
            np.testing.assert_allclose(nexts[a, i], env.step(a)[0], rtol=0, atol=1e-7)
    # the action moves the velocity by the force (0.001) either way
    np.testing.assert_allclose(nexts[2, 0, 1] - nexts[0, 0, 1], 0.002, atol=1e-9)

"""experiments/wimblepong_failure.py (issue 27, C5): the oracle remap reads each latent's action
off the generator's paddle move, so its table of moves must be the game's own; the distances
its coverage measure uses must be nearest-neighbour ones."""

from __future__ import annotations

import numpy as np
import torch

from ilpo.environments.registry import make_env
from ilpo.networks.vector import LatentModel


def test_the_oracles_paddle_moves_are_the_games() -> None:
    import experiments.wimblepong_failure as wf

    for action, move in enumerate(wf.PADDLE_MOVES):
        env = make_env("ilpo/Wimblepong-v0", seed=0)
        obs, _ = env.reset(seed=4)  # the paddle starts mid-height: every move is allowed
        nxt, *_ = env.step(action)
        np.testing.assert_allclose(nxt[0] - obs[0], move, atol=1e-6)
        env.close()


def test_oracle_actions_pick_the_move_nearest_each_latents_prediction() -> None:
    import experiments.wimblepong_failure as wf

    model = LatentModel(obs_dim=6, n_latents=3)
    states = torch.zeros(4, 6)

    # Given a generator whose latent k predicts a paddle move of (k - 1) * 0.1 in every state
    def predict(code: torch.Tensor) -> torch.Tensor:
        deltas = torch.zeros(len(code), 3, 6)
        deltas[:, :, 0] = torch.tensor([-0.1, 0.0, 0.1])
        return deltas

    model.predict_deltas = predict  # type: ignore[method-assign]
    # Then latent 0 reads as up (1), 1 as stay (0), 2 as down (2)
    latents = torch.tensor([0, 1, 2, 0])
    assert wf.oracle_actions(model, states, latents).tolist() == [1, 0, 2, 1]


def test_nearest_distances_are_to_the_nearest_other_point() -> None:
    import experiments.wimblepong_failure as wf

    points = np.array([[0.0, 0.0], [3.0, 4.0], [10.0, 0.0]])
    np.testing.assert_allclose(wf.nearest_distances(np.array([[0.0, 1.0]]), points), [1.0])
    # among the points themselves a point's nearest is another one, not itself
    np.testing.assert_allclose(
        wf.nearest_distances(points, points, skip_self=True), [5.0, 5.0, np.hypot(7.0, 4.0)]
    )

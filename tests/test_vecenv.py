"""The array environments reproduce gymnasium's, sub-environment by sub-environment."""

from __future__ import annotations

import numpy as np
import pytest

from ilpo.environments.registry import make_env
from ilpo.environments.vector import ARRAY_ENVS, ClassicControlVectorEnv, make_vector_env

SEEDS = [3, 11, 12, 40]


def run_reference(env_id: str, seed: int, actions: np.ndarray) -> list[tuple]:
    """What a single gymnasium env does under the same actions, resetting like remap_actions."""
    env = make_env(env_id)
    obs, _ = env.reset(seed=seed)
    rows = [(obs, 0.0, False, False, None)]
    for action in actions:
        next_obs, reward, terminated, truncated, _ = env.step(int(action))
        final = None
        if terminated or truncated:
            final = next_obs
            next_obs, _ = env.reset()
        rows.append((next_obs, float(reward), terminated, truncated, final))
    env.close()
    return rows


@pytest.mark.parametrize(
    ("env_id", "steps", "policy"),
    [
        ("CartPole-v1", 1100, "balance"),  # long balanced episodes reach the 500-step limit
        ("CartPole-v1", 300, "random"),
        ("MountainCar-v0", 450, "random"),  # two 200-step truncations
        ("Acrobot-v1", 1100, "random"),
        ("ilpo/CartPoleStochastic-v1", 300, "random"),
        ("ilpo/MountainCarStochastic-v0", 450, "random"),
        ("ilpo/AcrobotStochastic-v1", 600, "random"),
        # a point ends an episode: many resets. Slow only: deterministic Pong's resets are
        # in the "track" case below (each case asserts it covers episode ends), random
        # paddles in PongStochastic's
        pytest.param("ilpo/Pong-v0", 1500, "random", marks=pytest.mark.slow),
        ("ilpo/Pong-v0", 2500, "track"),  # rallies: bounces off both paddles
        ("ilpo/PongStochastic-v0", 1500, "random"),
    ],
)
def test_array_env_matches_gymnasium_step_by_step(env_id: str, steps: int, policy: str) -> None:
    vec = make_vector_env(env_id, len(SEEDS))
    assert isinstance(vec, ClassicControlVectorEnv)
    rng = np.random.default_rng(0)
    obs, _ = vec.reset(seed=SEEDS)
    actions = np.zeros((steps, len(SEEDS)), dtype=np.int64)
    rows = []
    for t in range(steps):
        if policy == "balance":  # push towards the pole's lean: keeps CartPole up for a while
            actions[t] = (obs[:, 2] + 0.5 * obs[:, 3] > 0).astype(np.int64)
        elif policy == "track":  # Pong: move the paddle towards the ball (1 up, 2 down)
            actions[t] = np.where(obs[:, 3] > obs[:, 0], 1, 2)
        else:
            actions[t] = rng.integers(vec.single_action_space.n, size=len(SEEDS))
        rows.append((obs, *vec.step(actions[t])))
        obs = rows[-1][1]
    for i, seed in enumerate(SEEDS):
        reference = run_reference(env_id, seed, actions[:, i])
        np.testing.assert_allclose(rows[0][0][i], reference[0][0], rtol=0, atol=1e-6)
        for t, (_, next_obs, reward, terminated, truncated, info) in enumerate(rows):
            ref_obs, ref_reward, ref_term, ref_trunc, ref_final = reference[t + 1]
            assert (terminated[i], truncated[i]) == (ref_term, ref_trunc), (seed, t)
            assert reward[i] == ref_reward
            np.testing.assert_allclose(next_obs[i], ref_obs, rtol=0, atol=1e-6)
            if ref_final is not None:
                assert info["_final_obs"][i]
                np.testing.assert_allclose(info["final_obs"][i], ref_final, rtol=0, atol=1e-6)
    ends = np.array([r[3] | r[4] for r in rows])
    assert ends.any(), "the check must cover episode ends"
    if env_id.startswith(("MountainCar", "ilpo/Mountain")) or policy == "balance":
        assert np.array([r[4] for r in rows]).any(), "the check must cover the time limit"


def test_reset_mask_reseeds_only_the_masked_sub_environments() -> None:
    vec = make_vector_env("CartPole-v1", 3)
    first, _ = vec.reset(seed=[1, 2, 3])
    vec.step(np.array([1, 1, 1]))
    again, _ = vec.reset(seed=[None, 2, None], options={"reset_mask": np.array([0, 1, 0], bool)})
    np.testing.assert_array_equal(again[1], first[1])
    assert not np.array_equal(again[0], first[0])  # stepped, not reset


def test_other_envs_fall_back_to_a_sync_vector_env_with_the_same_semantics() -> None:
    vec = make_vector_env("ilpo/PongPixels-v0", 2)
    assert "ilpo/PongPixels-v0" not in ARRAY_ENVS
    obs, _ = vec.reset(seed=[5, 6])
    env = make_env("ilpo/PongPixels-v0")
    ref, _ = env.reset(seed=6)
    np.testing.assert_array_equal(obs[1], ref)
    for _ in range(400):  # Pong episodes end after a point: autoreset as in the array envs
        obs, _, terminated, truncated, info = vec.step(np.array([0, 2]))
        ref, _, term, trunc, _ = env.step(2)
        assert terminated[1] == term and truncated[1] == trunc
        if term or trunc:
            np.testing.assert_array_equal(info["final_obs"][1], ref)
            ref, _ = env.reset()
        np.testing.assert_array_equal(obs[1], ref)
    vec.close()
    env.close()

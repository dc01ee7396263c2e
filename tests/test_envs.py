"""The studio's environments: stochastic variants and the two-player Pong."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from ilpo.environments.registry import PAPER_ENVS, check_env_id, env_info, make_env
from ilpo.remapping.evaluate import run_episodes


def test_every_paper_environment_is_discrete_with_a_shipped_expert() -> None:
    for env_id in PAPER_ENVS:
        info = check_env_id(env_id)
        assert info.n_actions >= 2 and info.expert is not None, env_id


def _trajectory(env_id: str, seed: int, actions: list[int]) -> np.ndarray:
    env = make_env(env_id)
    obs, _ = env.reset(seed=seed)
    out = [obs]
    for a in actions:
        obs, *_ = env.step(a)
        out.append(obs)
    return np.array(out)


def test_stochastic_mountaincar_is_noisy_but_reproducible_from_its_seed() -> None:
    actions = [2] * 30
    base = _trajectory("MountainCar-v0", 0, actions)
    noisy = _trajectory("ilpo/MountainCarStochastic-v0", 0, actions)
    again = _trajectory("ilpo/MountainCarStochastic-v0", 0, actions)
    assert np.array_equal(noisy, again)
    assert not np.allclose(noisy, base)
    assert np.allclose(noisy[0], base[0])  # same start: only the force is perturbed


def test_pong_rewards_a_ball_tracker_and_punishes_random_play() -> None:
    def tracker(obs: np.ndarray) -> int:
        gap = obs[3] - obs[0]  # ball y - own paddle y
        return 1 if gap > 0.03 else 2 if gap < -0.03 else 0

    rng = np.random.default_rng(0)
    assert np.mean(run_episodes("ilpo/Pong-v0", tracker, 5, seed=0)) > 5
    assert np.mean(run_episodes("ilpo/Pong-v0", lambda _: int(rng.integers(3)), 5, seed=0)) < -5
    info = env_info("ilpo/Pong-v0")
    assert (info.n_actions, info.obs_shape) == (3, (6,))


def test_pixel_pong_renders_the_same_game_as_an_image() -> None:
    env = make_env("ilpo/PongPixels-v0")
    obs, _ = env.reset(seed=1)
    assert obs.shape == (64, 64, 2) and obs.dtype == np.uint8  # previous and current frame
    assert obs.max() == 255 and (obs > 0).mean() < 0.05  # two paddles and a ball on black
    assert check_env_id("ilpo/PongPixels-v0").pixels  # trainable: it has an image model
    with pytest.raises(ValueError, match="vector states only"):
        check_env_id("ilpo/PongPixels-v0", pixels=False)  # recording, expert training


class _ImageEnv(gym.Env):
    observation_space = gym.spaces.Box(0, 255, (32, 32, 3), np.uint8)
    action_space = gym.spaces.Discrete(2)


def test_image_envs_without_an_image_model_are_refused() -> None:
    if "test/ImageOnly-v0" not in gym.registry:
        gym.register(id="test/ImageOnly-v0", entry_point=_ImageEnv)
    with pytest.raises(ValueError, match="images train only in ilpo/PongPixels-v0"):
        check_env_id("test/ImageOnly-v0")


STOCHASTIC = [e for e in PAPER_ENVS if e.startswith("ilpo/") and "Stochastic" in e]


def test_every_paper_environment_has_a_stochastic_variant() -> None:
    bases = {env_info(e).expert for e in STOCHASTIC}
    assert bases == {
        "CartPole-v1",
        "MountainCar-v0",
        "Acrobot-v1",
        "LunarLander-v3",
        "ilpo/Pong-v0",
        "ilpo/Wimblepong-v0",
    }


@pytest.mark.parametrize("env_id", [*STOCHASTIC, "ilpo/Pong-v0", "ilpo/PongPixels-v0"])
def test_studio_environments_pass_gymnasium_and_sb3_env_checkers(env_id: str) -> None:
    import gymnasium as gym
    from gymnasium.utils.env_checker import check_env as gym_check
    from stable_baselines3.common.env_checker import check_env as sb3_check

    env = gym.make(env_id)
    gym_check(env.unwrapped, skip_render_check=True)
    sb3_check(env, warn=False)
    env.close()


@pytest.mark.parametrize("env_id", ["ilpo/LunarLanderStochastic-v3", "ilpo/PongStochastic-v0"])
def test_new_stochastic_variants_are_noisy_but_reproducible(env_id: str) -> None:
    base_id = env_info(env_id).expert
    assert base_id is not None
    actions = [2] * 40
    noisy = _trajectory(env_id, 3, actions)
    assert np.array_equal(noisy, _trajectory(env_id, 3, actions))
    n = min(len(noisy), len(_trajectory(base_id, 3, actions)))
    assert not np.allclose(noisy[:n], _trajectory(base_id, 3, actions)[:n])

"""The paper's Pong (ilpo/Wimblepong-v0): its rules one by one, its pixel view, its vector copy."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ilpo.environments import wimblepong as w
from ilpo.environments.registry import check_env_id, env_info, make_env
from ilpo.environments.vector import make_vector_env

ENVS = ("ilpo/Wimblepong-v0", "ilpo/WimblepongStochastic-v0")


class FixedRng:
    """A stand-in generator that hands out given ``random()`` values in order."""

    def __init__(self, *values: float) -> None:
        self.values = list(values)

    def random(self) -> float:
        return self.values.pop(0)


def state(**values: float) -> list[float]:
    """A mid-court state: paddles centred, the ball at the centre at rest, m = 0.4."""
    s = [100.0, 100.0, 100.0, 100.0, 100.0, 100.0, 0.0, 0.0, 0.4, 0.0]
    for name, v in values.items():
        s[getattr(w, name.upper())] = v
    return s


def test_serve_angle_side_and_sign_follow_the_three_draws() -> None:
    # angle 0.5 * 40 = 20 degrees; 0.2 < 0.5: to the right; 0.7: downwards (negative vy).
    vx, vy = w.serve(FixedRng(0.5, 0.2, 0.7))  # type: ignore[arg-type]
    a = math.radians(20.0)
    assert vx == pytest.approx(3 * (math.cos(a) + 1) * 0.4)
    assert vy == pytest.approx(-6 * math.sin(a) * 0.4)
    vx, vy = w.serve(FixedRng(0.0, 0.9, 0.1))  # type: ignore[arg-type]
    assert (vx, vy) == pytest.approx((-2.4, 0.0))  # angle 0: flat, 3 * 2 * 0.4 to the left


def test_serves_cover_both_sides_and_signs_with_angles_below_40_degrees() -> None:
    env = make_env("ilpo/Wimblepong-v0")
    signs = set()
    for seed in range(200):
        env.reset(seed=seed)
        s = env.unwrapped.state
        angle = math.degrees(math.asin(abs(s[w.VY]) / (6 * 0.4)))
        assert 0 <= angle < 40
        assert abs(s[w.VX]) == pytest.approx(3 * (math.cos(math.radians(angle)) + 1) * 0.4)
        assert s[w.BX] == s[w.BY] == 100.0 and s[w.AGENT] == s[w.OPP] == 100.0
        assert s[w.SPEED] == 0.4 and s[w.LAST] == 0
        signs.add((np.sign(s[w.VX]), np.sign(s[w.VY])))
    assert signs == {(1, 1), (1, -1), (-1, 1), (-1, -1)}


def test_a_paddle_moves_3_px_and_refuses_a_move_past_half_its_height_from_an_edge() -> None:
    assert w.move_paddle(100.0, -3.0) == 97.0
    assert w.move_paddle(13.0, -3.0) == 10.0  # centre exactly half a paddle from the top
    assert w.move_paddle(12.0, -3.0) == 12.0  # refused: the paddle stays
    assert w.move_paddle(188.0, 3.0) == 188.0
    assert w.move_paddle(187.0, 3.0) == 190.0


def test_the_opponent_stays_within_its_2_px_dead_zone_and_else_moves_3_px() -> None:
    assert w.opponent_step(100.0, 101.9, 0.0) == 0.0
    assert w.opponent_step(100.0, 98.5, 0.0) == 0.0
    assert w.opponent_step(100.0, 98.0, 0.0) == -3.0  # 2 px above: up
    assert w.opponent_step(100.0, 103.0, 0.0) == 3.0
    assert w.opponent_step(100.0, 99.0, 4.5) == 3.0  # its aim is the ball plus the noise
    s = state(opp=100.0, by=101.0, bx=60.0, vx=1.0)
    w.frame(s, 0.0, 0.0)
    assert s[w.OPP] == 100.0


def test_a_hit_reflects_at_75_degrees_per_half_paddle_off_centre_and_speeds_the_ball_up() -> None:
    # Ball 5 px below the agent's paddle centre, overlapping it, flying left.
    s = state(bx=14.0, by=105.0, vx=-2.0, vy=0.0)
    assert w.frame(s, 0.0, 0.0) == 0.0
    b = math.radians(37.5)  # 75 * 5 / 10
    assert s[w.VX] == pytest.approx(3 * (math.cos(b) + 1) * 0.4)
    assert s[w.VY] == pytest.approx(8 * math.sin(b) * 0.4)  # the lower half: downwards
    assert s[w.SPEED] == pytest.approx(0.405) and s[w.LAST] == 1
    assert s[w.BX] == pytest.approx(14.0 + s[w.VX])  # the ball moves after the reflection
    # The opponent's paddle, hit 8 px above its centre (its aim keeps it still): up and left.
    s = state(opp=100.0, bx=188.0, by=92.0, vx=2.0, speed=0.6)
    w.frame(s, 0.0, 100.0 - 92.0)
    b = math.radians(-60.0)
    assert s[w.VX] == pytest.approx(-3 * (math.cos(b) + 1) * 0.6)
    assert s[w.VY] == pytest.approx(8 * math.sin(b) * 0.6)
    assert s[w.SPEED] == pytest.approx(0.605) and s[w.LAST] == 2


def test_a_paddle_does_not_reflect_the_ball_it_touched_last() -> None:
    s = state(bx=14.0, by=100.0, vx=-0.5)  # slow: it still overlaps after the hit
    w.frame(s, 0.0, 0.0)
    vx = s[w.VX]
    assert vx > 0
    s[w.BX], s[w.VX] = 13.0, -0.1  # back over the paddle at once: no second reflection
    w.frame(s, 0.0, 0.0)
    assert s[w.VX] == -0.1 and s[w.SPEED] == pytest.approx(0.405)
    assert not w.touches(w.AGENT_X, 100.0, 20.0, 100.0)  # 10 px apart: no overlap
    assert not w.touches(w.AGENT_X, 100.0, 14.0, 112.6)  # just below the paddle


def test_walls_flip_vy_with_a_look_ahead_of_its_size() -> None:
    s = state(bx=50.0, by=7.0, vy=-2.0)  # after the move y = 5: 5 - 2 - 2 = 1 > 0
    w.frame(s, 0.0, 0.0)
    assert s[w.VY] == -2.0
    w.frame(s, 0.0, 0.0)  # y = 3: 3 - 2 - 2 <= 0: flipped
    assert s[w.BY] == 3.0 and s[w.VY] == 2.0
    s = state(bx=50.0, by=194.0, vy=2.0)  # y = 196: 196 + 2 + 2 >= 200
    w.frame(s, 0.0, 0.0)
    assert s[w.VY] == -2.0
    s = state(bx=50.0, by=3.0, vy=2.0)  # moving away from the top wall: no flip
    w.frame(s, 0.0, 0.0)
    assert s[w.VY] == 2.0


def test_points_score_on_the_right_sides() -> None:
    s = state(bx=-1.0, by=20.0, vx=-1.0)  # past x <= -2: the opponent's point
    assert w.frame(s, 0.0, 0.0) == -10.0
    s = state(bx=197.5, by=20.0, vx=0.5)  # past x >= 198: the agent's point
    assert w.frame(s, 0.0, 0.0) == 10.0
    s = state(bx=-0.5, by=20.0, vx=-1.0)  # x = -1.5: play goes on
    assert w.frame(s, 0.0, 0.0) == 0.0


def test_a_step_repeats_the_action_for_3_frames_and_stops_early_at_a_point() -> None:
    env = make_env("ilpo/Wimblepong-v0")
    env.reset(seed=0)
    u = env.unwrapped
    u.state = state(bx=60.0, by=50.0, vx=1.0, vy=0.5)
    obs, reward, terminated, truncated, _ = env.step(1)  # up
    assert u.state[w.AGENT] == 91.0 and u.state[w.BX] == 63.0 and u.state[w.BY] == 51.5
    assert reward == 0.0 and not terminated and not truncated
    assert obs[4] == pytest.approx(62.0 / 100 - 1) and obs[5] == pytest.approx(51.0 / 100 - 1)
    u.state = state(bx=-1.5, by=150.0, vx=-1.0)  # scores on the first frame
    generator = u.np_random.bit_generator.state
    _, reward, terminated, _, _ = env.step(2)
    assert reward == -10.0 and terminated
    assert u.state[w.BX] == -2.5 and u.state[w.AGENT] == 103.0  # one frame, not three
    rng = np.random.default_rng()
    rng.bit_generator.state = generator
    rng.random()  # exactly one opponent draw was taken
    assert u.np_random.bit_generator.state == rng.bit_generator.state


def test_the_observation_is_the_area_normalised_to_minus_one_one() -> None:
    obs = w.observe_one(state(agent=10.0, opp=190.0, bx=-2.5, by=0.0, pbx=200.0, pby=150.0))
    assert obs.dtype == np.float32
    assert obs.tolist() == pytest.approx([-0.9, 0.9, -1.0, -1.0, 1.0, 0.5])
    rows = np.array([state(bx=b) for b in (-3.0, 50.0, 250.0)])
    assert np.array_equal(w.observe(rows), np.array([w.observe_one(list(r)) for r in rows]))


def test_the_stochastic_variant_scales_the_paddle_speed_and_is_reproducible() -> None:
    def paddle(env_id: str, seed: int) -> list[float]:
        env = make_env(env_id)
        env.reset(seed=seed)
        out = []
        for _ in range(5):
            obs, *_ = env.step(2)
            out.append(float(obs[0]))
        return out

    base = paddle("ilpo/Wimblepong-v0", 3)
    noisy = paddle("ilpo/WimblepongStochastic-v0", 3)
    assert noisy == paddle("ilpo/WimblepongStochastic-v0", 3)
    assert base == pytest.approx([(100 + 9 * k) / 100 - 1 for k in range(1, 6)])
    steps = np.diff([100.0] + [(v + 1) * 100 for v in noisy])
    assert not np.allclose(steps, 9.0) and np.all((steps >= 4.5) & (steps <= 13.5))


def test_pixel_and_vector_views_of_one_state_agree() -> None:
    vec, pix = make_env("ilpo/Wimblepong-v0"), make_env("ilpo/WimblepongPixels-v0")
    v, _ = vec.reset(seed=5)
    p, _ = pix.reset(seed=5)
    assert p.shape == (64, 64, 2) and p.dtype == np.uint8
    rng = np.random.default_rng(0)
    previous = w.render_state(v)
    for _ in range(300):
        a = int(rng.integers(3))
        v, rv, tv, _, _ = vec.step(a)
        p, rp, tp, _, _ = pix.step(a)
        assert (rv, tv) == (rp, tp)
        frame = w.render_state(v)
        assert np.array_equal(p[..., 1:], frame) and np.array_equal(p[..., :1], previous)
        previous = frame
        if tv:
            v, _ = vec.reset()
            p, _ = pix.reset()
            previous = w.render_state(v)
            assert np.array_equal(p[..., 0:1], p[..., 1:2])
    # The full-size frame puts each object where the vector says, in the original's colours.
    rgb = w.render_rgb(np.array([-0.5, 0.25, 0.1, -0.2, 0.0, 0.0], np.float32))
    for colour, (x, y) in (
        (w.AGENT_COLOUR, (10.0, 50.0)),
        (w.OPPONENT_COLOUR, (191.0, 125.0)),
        (w.BALL_COLOUR, (110.0, 80.0)),
    ):
        rows, cols = np.nonzero((rgb == colour).all(axis=2))
        assert abs(rows.mean() + 0.5 - y) <= 0.5 and abs(cols.mean() + 0.5 - x) <= 0.5
    assert tuple(rgb[0, 100]) == w.BACKGROUND


def test_the_downsampled_frame_is_the_area_mean_of_the_grey_full_frame() -> None:
    rgb = w.render_rgb(np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0], np.float32))
    small = w.downsample(rgb)[..., 0]
    assert small.shape == (64, 64)
    grey = rgb.astype(np.float64) @ np.array([0.299, 0.587, 0.114])
    # Output pixel 0 averages source rows/columns [0, 3.125): the background there.
    assert small[0, 0] == round(grey[:3, :3].mean())
    assert w._AREA.sum(axis=1) == pytest.approx(np.ones(64))
    assert small.astype(float).mean() == pytest.approx(grey.mean(), abs=1.0)


def test_the_observed_frame_is_the_downsampled_full_frame() -> None:
    rng = np.random.default_rng(0)
    vectors = rng.uniform(-1, 1, (40, 6)).astype(np.float32)
    vectors[:15, 2] = -0.9  # the ball over the agent's paddle: drawn under it
    vectors[:15, 3] = vectors[:15, 0]
    vectors[15:20, 2:4] = [-1.0, -1.0]  # clipped at the corner
    for v in vectors:
        fast = w.render_state(v).astype(int)
        full = w.downsample(w.render_rgb(v)).astype(int)
        assert np.abs(fast - full).max() <= 1
        assert (fast != full).mean() < 0.01


@pytest.mark.parametrize("env_id", ENVS)
def test_the_vector_copy_equals_the_single_env_step_by_step(env_id: str) -> None:
    n = 3
    seeds = [11, 12, 13]
    venv = make_vector_env(env_id, n)
    envs = [make_env(env_id) for _ in range(n)]
    obs, _ = venv.reset(seed=seeds)
    singles = [e.reset(seed=s)[0] for e, s in zip(envs, seeds, strict=True)]
    assert np.array_equal(obs, np.array(singles))
    rng = np.random.default_rng(1)
    ends = 0
    for t in range(3000):
        # A ball-tracker (long rallies) mixed with random moves.
        track = np.where(
            obs[:, 3] < obs[:, 0] - 0.02, 1, np.where(obs[:, 3] > obs[:, 0] + 0.02, 2, 0)
        )
        actions = np.where(rng.random(n) < 0.2, rng.integers(0, 3, n), track)
        obs, rewards, terminated, truncated, info = venv.step(actions)
        assert not truncated.any()
        for i, env in enumerate(envs):
            o, r, term, trunc, _ = env.step(int(actions[i]))
            assert (rewards[i], terminated[i], trunc) == (r, term, False), (t, i)
            if term:
                ends += 1
                assert np.array_equal(info["final_obs"][i], o), (t, i)
                o, _ = env.reset()
            assert np.array_equal(obs[i], o), (t, i)
    assert ends >= 5  # the comparison went through several rallies and resets


def test_wimblepong_is_registered_with_its_expert_key_and_pixel_twin() -> None:
    for env_id in (*ENVS, "ilpo/WimblepongPixels-v0"):
        info = check_env_id(env_id)
        assert info.n_actions == 3 and info.expert == "ilpo/Wimblepong-v0"
    assert env_info("ilpo/WimblepongPixels-v0").obs_shape == (64, 64, 2)
    assert make_env("ilpo/Wimblepong-v0").spec.max_episode_steps is None  # no step limit


@pytest.mark.parametrize("env_id", [*ENVS, "ilpo/WimblepongPixels-v0"])
def test_wimblepong_passes_the_gymnasium_and_sb3_env_checkers(env_id: str) -> None:
    import gymnasium as gym
    from gymnasium.utils.env_checker import check_env as gym_check
    from stable_baselines3.common.env_checker import check_env as sb3_check

    env = gym.make(env_id)
    gym_check(env.unwrapped, skip_render_check=True)
    sb3_check(env, warn=False)
    env.close()

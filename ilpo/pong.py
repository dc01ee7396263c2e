"""A two-player Pong against a scripted opponent, from a state vector or from pixels.

Follows the design of the ILPO-MP authors' group's public environment (reference notes):
actions stay/up/down, frame-skip 3, a 6-value observation in [-1, 1] (own paddle y, opponent
paddle y, ball x, ball y, previous ball x, previous ball y), a scripted opponent that follows
the ball with a little noise, reward +-10, and the episode ends after each point.
The pixel variant renders the same state as a 64x64 grey-scale image.
"""

from __future__ import annotations

from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces

PADDLE_X = 0.9
PADDLE_HALF = 0.2
PADDLE_SPEED = 0.05
OPPONENT_SPEED = 0.02
BALL_SPEED = 0.04
FRAME_SKIP = 3
IMAGE_SIZE = 64
MAX_EPISODE_STEPS = 1000


class PongEnv(gym.Env):
    """Agent paddle on the left (x = -0.9), scripted opponent on the right (x = +0.9)."""

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 30}

    def __init__(
        self, pixels: bool = False, render_mode: str | None = None, paddle_noise: float = 0.0
    ) -> None:
        self.pixels = pixels
        self.paddle_noise = paddle_noise
        """Uniform relative noise on the own paddle's speed per step (the stochastic variant)."""
        self.render_mode = render_mode
        self.action_space = spaces.Discrete(3)
        if pixels:
            self.observation_space = spaces.Box(0, 255, (IMAGE_SIZE, IMAGE_SIZE, 1), np.uint8)
        else:
            self.observation_space = spaces.Box(-1.0, 1.0, (6,), np.float32)
        self._state = np.zeros(8, dtype=np.float64)  # own, opp, bx, by, pbx, pby, vx, vy

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        rng = self.np_random
        angle = rng.uniform(-np.pi / 4, np.pi / 4)
        direction = rng.choice([-1.0, 1.0])
        vx, vy = direction * BALL_SPEED * np.cos(angle), BALL_SPEED * np.sin(angle)
        by = rng.uniform(-0.5, 0.5)
        self._state[:] = (0.0, 0.0, 0.0, by, 0.0, by, vx, vy)
        return self._observation(), {}

    def step(self, action):
        assert self.action_space.contains(action), f"{action!r} invalid"
        move = (0.0, PADDLE_SPEED, -PADDLE_SPEED)[int(action)]
        if self.paddle_noise:
            move *= 1.0 + self.np_random.uniform(-self.paddle_noise, self.paddle_noise)
        reward = 0.0
        terminated = False
        s = self._state
        s[4], s[5] = s[2], s[3]
        for _ in range(FRAME_SKIP):
            s[0] = np.clip(s[0] + move, -1 + PADDLE_HALF, 1 - PADDLE_HALF)
            target = s[3] + self.np_random.normal(0.0, 0.05)
            s[1] = np.clip(
                s[1] + np.clip(target - s[1], -OPPONENT_SPEED, OPPONENT_SPEED),
                -1 + PADDLE_HALF,
                1 - PADDLE_HALF,
            )
            s[2] += s[6]
            s[3] += s[7]
            if abs(s[3]) > 1.0:  # walls
                s[3] = np.sign(s[3]) * 2.0 - s[3]
                s[7] = -s[7]
            for side, paddle in ((-1.0, s[0]), (1.0, s[1])):
                if side * s[2] >= PADDLE_X and side * s[6] > 0:
                    offset = (s[3] - paddle) / PADDLE_HALF
                    if abs(offset) <= 1.0:  # hit: the angle follows the point of contact
                        angle = offset * np.pi / 3
                        s[6] = -side * BALL_SPEED * np.cos(angle)
                        s[7] = BALL_SPEED * np.sin(angle)
                        s[2] = side * PADDLE_X
                    else:  # miss: a point for the other side
                        reward = 10.0 if side > 0 else -10.0
                        terminated = True
            if terminated:
                break
        np.clip(s[2:6], -1.0, 1.0, out=s[2:6])
        return self._observation(), reward, terminated, False, {}

    def _vector(self) -> np.ndarray:
        return self._state[:6].astype(np.float32)

    def _observation(self) -> np.ndarray:
        return self.render_frame() if self.pixels else self._vector()

    def render_frame(self) -> np.ndarray:
        """The state as a 64x64x1 uint8 image: paddles and ball in white on black."""
        img = np.zeros((IMAGE_SIZE, IMAGE_SIZE, 1), dtype=np.uint8)

        def to_px(v: float) -> int:
            return int(np.clip((1.0 - v) / 2.0 * (IMAGE_SIZE - 1), 0, IMAGE_SIZE - 1))

        half = max(1, int(PADDLE_HALF / 2.0 * IMAGE_SIZE))
        for x, y in ((-PADDLE_X, self._state[0]), (PADDLE_X, self._state[1])):
            col = to_px(-x)
            row = to_px(y)
            img[max(0, row - half) : row + half + 1, max(0, col - 1) : col + 1, 0] = 255
        row, col = to_px(self._state[3]), to_px(-self._state[2])
        img[max(0, row - 1) : row + 1, max(0, col - 1) : col + 1, 0] = 255
        return img

    def render(self):
        if self.render_mode == "rgb_array":
            return np.repeat(self.render_frame(), 3, axis=2)
        return None


def register() -> None:
    if "ilpo/Pong-v0" not in gym.registry:
        gym.register(id="ilpo/Pong-v0", entry_point=PongEnv, max_episode_steps=MAX_EPISODE_STEPS)
    if "ilpo/PongPixels-v0" not in gym.registry:
        gym.register(
            id="ilpo/PongPixels-v0",
            entry_point=PongEnv,
            kwargs={"pixels": True},
            max_episode_steps=MAX_EPISODE_STEPS,
        )

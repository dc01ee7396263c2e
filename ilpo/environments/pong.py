"""Our own two-player Pong variant against a scripted opponent, from a state vector or pixels.

This is not the paper's Pong (that is ``ilpo/Wimblepong-v0``, ``ilpo.environments.wimblepong``):
here the paddles are twice as tall, the opponent is slower than the ball, the ball's speed is
constant, bounces reach 60 degrees and episodes stop at 1,000 steps, so a ball-tracking
heuristic wins almost every point. It stays as a second, easier Pong.

Follows the design of the ILPO-MP authors' group's public environment (reference notes):
actions stay/up/down, frame-skip 3, a 6-value observation in [-1, 1] (own paddle y, opponent
paddle y, ball x, ball y, previous ball x, previous ball y), a scripted opponent that follows
the ball with a little noise, reward +-10, and the episode ends after each point.
The pixel variant renders the same state as 64x64 grey-scale images, a stack of the previous
and the current frame (``FRAME_STACK``): one frame cannot show where the ball is going, and
the vector observation carries the previous ball position for the same reason.
"""

from __future__ import annotations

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
FRAME_STACK = 2
MAX_EPISODE_STEPS = 1000


def paddle_spaces(pixels: bool, frame_stack: int) -> tuple[spaces.Discrete, spaces.Box]:
    """The action and observation spaces of a two-paddle Pong (ours and Wimblepong): up, stay,
    down; 6 floats in [-1, 1], or ``frame_stack`` 64x64 grey frames, oldest first."""
    if frame_stack < 1:
        raise ValueError(f"frame_stack must be at least 1, got {frame_stack}")
    if pixels:
        shape = (IMAGE_SIZE, IMAGE_SIZE, frame_stack)  # oldest frame first, channels last
        return spaces.Discrete(3), spaces.Box(0, 255, shape, np.uint8)
    return spaces.Discrete(3), spaces.Box(-1.0, 1.0, (6,), np.float32)


class PaddleEnv(gym.Env):
    """What both Pongs share: their spaces, the paddle-speed noise of the stochastic variants
    and the pixel view's stack of frames. A subclass keeps the state and draws it
    (``_vector``, ``render_frame``)."""

    # typed by gymnasium's Env.metadata (an instance variable there; it is the class's)
    metadata = {"render_modes": ["rgb_array"], "render_fps": 30}  # noqa: RUF012 (gymnasium's API)

    def __init__(
        self,
        pixels: bool = False,
        render_mode: str | None = None,
        paddle_noise: float = 0.0,
        frame_stack: int = FRAME_STACK,
    ) -> None:
        self.action_space, self.observation_space = paddle_spaces(pixels, frame_stack)
        self.pixels = pixels
        self.frame_stack = frame_stack
        self.paddle_noise = paddle_noise
        """Uniform relative noise on the own paddle's speed per step (the stochastic variant)."""
        self.render_mode = render_mode
        self._frames: list[np.ndarray] = []  # the last frame_stack frames, oldest first
        self._init_state()

    def _init_state(self) -> None:
        """The subclass's state before the first reset."""
        raise NotImplementedError

    def _vector(self) -> np.ndarray:
        raise NotImplementedError

    def render_frame(self) -> np.ndarray:
        raise NotImplementedError

    def _speed_factor(self) -> float:
        """This step's factor on the own paddle's speed (one draw, only when noisy)."""
        if not self.paddle_noise:
            return 1.0
        return 1.0 + float(self.np_random.uniform(-self.paddle_noise, self.paddle_noise))

    def _first_frames(self) -> None:
        if self.pixels:  # the stack starts as copies of the first frame
            self._frames = [self.render_frame()] * self.frame_stack

    def _next_frame(self) -> None:
        if self.pixels:
            self._frames = [*self._frames[1:], self.render_frame()]

    def _observation(self) -> np.ndarray:
        return np.concatenate(self._frames, axis=2) if self.pixels else self._vector()


class PongEnv(PaddleEnv):
    """Agent paddle on the left (x = -0.9), scripted opponent on the right (x = +0.9)."""

    def _init_state(self) -> None:
        self._state = np.zeros(8, dtype=np.float64)  # own, opp, bx, by, pbx, pby, vx, vy

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        rng = self.np_random
        angle = rng.uniform(-np.pi / 4, np.pi / 4)
        direction = rng.choice([-1.0, 1.0])
        vx, vy = direction * BALL_SPEED * np.cos(angle), BALL_SPEED * np.sin(angle)
        by = rng.uniform(-0.5, 0.5)
        self._state[:] = (0.0, 0.0, 0.0, by, 0.0, by, vx, vy)
        self._first_frames()
        return self._observation(), {}

    def step(self, action):
        assert self.action_space.contains(action), f"{action!r} invalid"
        move = (0.0, PADDLE_SPEED, -PADDLE_SPEED)[int(action)] * self._speed_factor()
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
        self._next_frame()
        return self._observation(), reward, terminated, False, {}

    def _vector(self) -> np.ndarray:
        return self._state[:6].astype(np.float32)

    def render_frame(self) -> np.ndarray:
        """The current state as one 64x64x1 uint8 image: paddles and ball in white on black.

        Drawn from the float32 observation, so that a dataset rendered from recorded vector
        states has exactly the frames this environment shows.
        """
        return render_state(self._vector())

    def render(self):
        if self.render_mode == "rgb_array":
            return np.repeat(self.render_frame(), 3, axis=2)
        return None


def to_pixel(v: float) -> float:
    """Continuous row (of a y) or column (of a -x) of a coordinate in [-1, 1]: +1 is pixel 0."""
    return float(np.clip((1.0 - v) / 2.0 * (IMAGE_SIZE - 1), 0, IMAGE_SIZE - 1))


#: Paddle half-height in rows; a paddle covers rows round(p) - PADDLE_ROWS .. + PADDLE_ROWS.
PADDLE_ROWS = max(1, int(PADDLE_HALF / 2.0 * IMAGE_SIZE))


def _pair(p: float) -> slice:
    """The 2 pixels centred nearest to p (their centre is within half a pixel of p)."""
    start = int(np.clip(np.floor(p - 0.5), 0, IMAGE_SIZE - 2))
    return slice(start, start + 2)


def render_state(vector: np.ndarray) -> np.ndarray:
    """A frame from the first four values of an observation (own y, opponent y, ball x, y).

    Paddles are 2 columns wide at x = -0.9 (own, left) and +0.9, 2 * PADDLE_ROWS + 1 rows
    tall; the ball is a 2x2 square. Each is centred within a pixel of its coordinate
    (``to_pixel``), clipped at the border.
    """
    own, opp, bx, by = (float(v) for v in vector[:4])
    img = np.zeros((IMAGE_SIZE, IMAGE_SIZE, 1), dtype=np.uint8)
    for x, y in ((-PADDLE_X, own), (PADDLE_X, opp)):
        row = round(to_pixel(y))
        img[max(0, row - PADDLE_ROWS) : row + PADDLE_ROWS + 1, _pair(to_pixel(-x)), 0] = 255
    img[_pair(to_pixel(by)), _pair(to_pixel(-bx)), 0] = 255
    return img


def register() -> None:
    if "ilpo/Pong-v0" not in gym.registry:
        # gymnasium's EnvCreator protocol takes **kwargs only, not a class's named parameters
        gym.register(id="ilpo/Pong-v0", entry_point=PongEnv, max_episode_steps=MAX_EPISODE_STEPS)  # type: ignore[arg-type]
    if "ilpo/PongPixels-v0" not in gym.registry:
        gym.register(
            id="ilpo/PongPixels-v0",
            entry_point=PongEnv,  # type: ignore[arg-type]  # (as above)
            kwargs={"pixels": True},
            max_episode_steps=MAX_EPISODE_STEPS,
        )

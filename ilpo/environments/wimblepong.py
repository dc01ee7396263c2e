"""The paper's two-player Pong ("Wimblepong"), written from its rules, against a scripted opponent.

ILPO-MP's Pong is "a custom environment ... available on github" (paper A.1), most likely the
authors' lab's two-player Wimblepong; its rules are gathered in
``shared/reference/paper-setup-notes.md`` (section 1). This module implements them in our own
code, in pixels and frames of a 200 x 200 game area (y grows downwards, row 0 at the top):

- Paddles 5 x 20 px, the agent's centre at x = 10, the opponent's at x = 191, both starting at
  mid-height. A paddle moves ``PADDLE_SPEED`` = 3 px per frame; a move that would put its centre
  closer than half its height to the top or bottom edge is refused (the paddle stays).
- The ball, 5 x 5 px, is served from the centre: an angle a uniform in [0, 40) degrees, a random
  horizontal side, a random vertical sign, a speed multiplier m = 0.4,
  vx = +-3 (cos a + 1) m, vy = +-6 sin a m.
- One frame: both paddles move (agent, then opponent); paddle-ball collisions (overlap of the
  two open rectangles) reflect the ball unless that paddle touched it last; the ball moves;
  past x <= -2 the opponent scores, past x >= 198 the agent does; otherwise a top or bottom wall
  within |vy| of the ball's edge (2 px from its centre) flips vy when the ball moves towards it.
- A reflection off-centre d = (ball y - paddle y) / 10 gives a bounce angle b = 75 d degrees
  and vx = +-3 (cos b + 1) m away from the paddle, vy = 8 m sin b (the upper half of a paddle
  sends the ball up); then m += 0.005: the ball speeds up at every hit.
- The opponent ("SimpleAI") re-aims every frame at the ball's y plus uniform noise in [-2, 2) px:
  it stays when its centre is within 2 px of the aim, else moves 3 px towards it.
- One step repeats the agent's action for ``FRAME_SKIP`` = 3 frames, stopping early at a point;
  reward +10 when the agent scores, -10 when the opponent does; the episode ends at the first
  point and has no step limit (the ball's speed-up ends every rally: past about 250 hits it
  moves more than a paddle's width per frame).
- Vector observation (6 float32 in [-1, 1]): own paddle y, opponent paddle y, ball x, ball y and
  the ball's x, y one frame earlier; coordinates clipped to the area and mapped by 2 v / 200 - 1.
  At a reset the previous position is the current one.

The pixel view draws the same state as the original's 200 x 200 RGB game area (background
(33, 1, 36), the agent's paddle (75, 170, 106), the opponent's (202, 46, 85), the ball white;
``render_rgb``) and observes it downsampled, as stated here: converted to grey (ITU-R 601 luma)
and area-averaged to 64 x 64 (each output pixel the mean over its 3.125 x 3.125 source square),
a stack of the previous and the current frame (``FRAME_STACK``; the latent model's image sides
are powers of two, and one frame cannot show where the ball is going). Frames are drawn from
the float32 vector observation, so a dataset rendered from recorded vector states has exactly
the frames this environment shows.

The stochastic variant (``paddle_noise``) scales the agent's paddle speed by 1 + U(-noise, noise)
once per step, drawn before the frames from the environment's generator.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np

from ilpo.environments.pong import IMAGE_SIZE, PaddleEnv

WIDTH = HEIGHT = 200
PADDLE_W, PADDLE_H = 5.0, 20.0
AGENT_X, OPPONENT_X = 10.0, 191.0
PADDLE_SPEED = 3.0
BALL_SIZE = 5.0
SERVE_MAX_DEG = 40.0
BOUNCE_MAX_DEG = 75.0
START_SPEED = 0.4
SPEED_UP = 0.005
LEFT_GOAL, RIGHT_GOAL = -2.0, 198.0
AI_NOISE = 2.0
"""The opponent's aim is the ball's y plus U[-AI_NOISE, AI_NOISE)."""
AI_DEAD_ZONE = 2.0
"""The opponent stays while its centre is within this many px of its aim."""
FRAME_SKIP = 3
REWARD = 10.0
FRAME_STACK = 2
STOCHASTIC_PADDLE_NOISE = 0.5

BACKGROUND = (33, 1, 36)
AGENT_COLOUR = (75, 170, 106)
OPPONENT_COLOUR = (202, 46, 85)
BALL_COLOUR = (255, 255, 255)

# State layout: agent y, opponent y, ball x, ball y, previous ball x, previous ball y, vx, vy,
# speed multiplier, last touch (0 none, 1 agent, 2 opponent).
AGENT, OPP, BX, BY, PBX, PBY, VX, VY, SPEED, LAST = range(10)
STATE_SIZE = 10


def serve(rng: np.random.Generator) -> tuple[float, float]:
    """A serve's (vx, vy): three draws from ``rng``, in this order (angle, side, vertical sign)."""
    angle = math.radians(rng.random() * SERVE_MAX_DEG)
    side = 1.0 if rng.random() < 0.5 else -1.0
    sign = 1.0 if rng.random() < 0.5 else -1.0
    vx = side * 3.0 * (math.cos(angle) + 1.0) * START_SPEED
    vy = sign * 6.0 * math.sin(angle) * START_SPEED
    return vx, vy


def initial_state(rng: np.random.Generator) -> np.ndarray:
    vx, vy = serve(rng)
    mid = HEIGHT / 2
    cx, cy = WIDTH / 2, HEIGHT / 2
    return np.array([mid, mid, cx, cy, cx, cy, vx, vy, START_SPEED, 0.0])


def move_paddle(y: float, step: float) -> float:
    """The paddle's centre after a move of ``step`` px (negative up), or unchanged if refused."""
    new = y + step
    return new if PADDLE_H / 2 <= new <= HEIGHT - PADDLE_H / 2 else y


def opponent_step(opp_y: float, ball_y: float, noise: float) -> float:
    """The scripted opponent's move this frame (px, negative up) for an aim of ball y + noise."""
    diff = opp_y - (ball_y + noise)
    if abs(diff) < AI_DEAD_ZONE:
        return 0.0
    return -PADDLE_SPEED if diff > 0 else PADDLE_SPEED


def touches(paddle_x: float, paddle_y: float, bx: float, by: float) -> bool:
    """Whether the paddle's and the ball's open rectangles overlap."""
    return (
        abs(bx - paddle_x) < (PADDLE_W + BALL_SIZE) / 2
        and abs(by - paddle_y) < (PADDLE_H + BALL_SIZE) / 2
    )


def reflect(paddle_y: float, by: float, away: float, speed: float) -> tuple[float, float]:
    """(vx, vy) after a hit: the bounce angle grows with the distance from the paddle's centre."""
    bounce = math.radians(BOUNCE_MAX_DEG * (by - paddle_y) / (PADDLE_H / 2))
    return away * 3.0 * (math.cos(bounce) + 1.0) * speed, 8.0 * math.sin(bounce) * speed


def frame(s: list[float], agent_move: float, opponent_noise: float) -> float:
    """One frame on the state ``s`` in place; the reward of the point it ends, else 0.

    ``s`` is a list of Python floats (a numpy row works too, 5x slower): the same IEEE double
    arithmetic either way.
    """
    s[AGENT] = move_paddle(s[AGENT], agent_move)
    s[OPP] = move_paddle(s[OPP], opponent_step(s[OPP], s[BY], opponent_noise))
    for who, x, y, away in ((1.0, AGENT_X, s[AGENT], 1.0), (2.0, OPPONENT_X, s[OPP], -1.0)):
        if s[LAST] != who and touches(x, y, s[BX], s[BY]):
            s[VX], s[VY] = reflect(y, s[BY], away, s[SPEED])
            s[SPEED] += SPEED_UP
            s[LAST] = who
    s[PBX], s[PBY] = s[BX], s[BY]
    s[BX] += s[VX]
    s[BY] += s[VY]
    if s[BX] <= LEFT_GOAL:
        return -REWARD
    if s[BX] >= RIGHT_GOAL:
        return REWARD
    half = BALL_SIZE // 2  # the original's integer half-size (2 px) for the wall test
    reach = abs(s[VY])
    if (s[VY] < 0 and s[BY] - half - reach <= 0) or (s[VY] > 0 and s[BY] + half + reach >= HEIGHT):
        s[VY] = -s[VY]
    return 0.0


def observe(s: np.ndarray) -> np.ndarray:
    """The 6-value vector observation of a state (rows of states work too)."""
    s = np.asarray(s)
    ys = np.clip(s[..., [AGENT, OPP, BY, PBY]], 0.0, HEIGHT) / HEIGHT * 2.0 - 1.0
    xs = np.clip(s[..., [BX, PBX]], 0.0, WIDTH) / WIDTH * 2.0 - 1.0
    out = np.stack([ys[..., 0], ys[..., 1], xs[..., 0], ys[..., 2], xs[..., 1], ys[..., 3]], -1)
    return out.astype(np.float32)


def _unit(v: float, size: float) -> float:
    return min(max(v, 0.0), size) / size * 2.0 - 1.0


def observe_one(s: list[float]) -> np.ndarray:
    """``observe`` of one state with Python floats (the same operations, a tenth of the time)."""
    return np.array(
        [
            _unit(s[AGENT], HEIGHT),
            _unit(s[OPP], HEIGHT),
            _unit(s[BX], WIDTH),
            _unit(s[BY], HEIGHT),
            _unit(s[PBX], WIDTH),
            _unit(s[PBY], HEIGHT),
        ],
        dtype=np.float32,
    )


class WimblepongEnv(PaddleEnv):
    """The agent plays the left paddle against the scripted opponent (see the module docstring)."""

    def _init_state(self) -> None:
        self.state: list[float] = [0.0] * STATE_SIZE

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.state = initial_state(self.np_random).tolist()
        self._first_frames()
        return self._observation(), {}

    def step(self, action):
        if action not in (0, 1, 2):
            raise ValueError(f"{action!r} invalid: actions are 0 stay, 1 up, 2 down")
        speed = PADDLE_SPEED * self._speed_factor()
        move = (0.0, -speed, speed)[int(action)]  # stay, up, down
        reward = 0.0
        for _ in range(FRAME_SKIP):
            noise = self.np_random.random() * 2 * AI_NOISE - AI_NOISE
            reward = frame(self.state, move, noise)
            if reward:
                break
        self._next_frame()
        return self._observation(), reward, bool(reward), False, {}

    def _vector(self) -> np.ndarray:
        return observe_one(self.state)

    def render_frame(self) -> np.ndarray:
        """The observed frame of the current state: (64, 64, 1) uint8 (see ``render_state``)."""
        return render_state(observe_one(self.state))

    def render(self):
        if self.render_mode == "rgb_array":
            return render_rgb(observe_one(self.state))
        return None


def _positions(vector: np.ndarray) -> tuple[float, float, float, float]:
    """Agent y, opponent y, ball x, ball y in px from a vector observation's first four values."""
    own, opp, bx, by = (float(v) for v in np.asarray(vector, dtype=np.float32)[:4])
    return (
        (own + 1) / 2 * HEIGHT,
        (opp + 1) / 2 * HEIGHT,
        (bx + 1) / 2 * WIDTH,
        (by + 1) / 2 * HEIGHT,
    )


def _box(cx: float, cy: float, w: float, h: float) -> tuple[int, int, int, int]:
    """Rows top:bottom, columns left:right of a rectangle: the truncated edges, as the original
    draws, clipped to the area."""
    top, left = int(max(0.0, cy - h / 2)), int(max(0.0, cx - w / 2))
    bottom = min(HEIGHT, int(max(0.0, cy + h / 2)))
    right = min(WIDTH, int(max(0.0, cx + w / 2)))
    return top, bottom, left, right


def _boxes(vector: np.ndarray) -> list[tuple[tuple[int, int, int, int], tuple[int, int, int]]]:
    """The drawn rectangles of a vector observation in drawing order: ball, then the paddles."""
    own, opp, bx, by = _positions(vector)
    return [
        (_box(bx, by, BALL_SIZE, BALL_SIZE), BALL_COLOUR),
        (_box(AGENT_X, own, PADDLE_W, PADDLE_H), AGENT_COLOUR),
        (_box(OPPONENT_X, opp, PADDLE_W, PADDLE_H), OPPONENT_COLOUR),
    ]


def render_rgb(vector: np.ndarray) -> np.ndarray:
    """The 200 x 200 x 3 uint8 game area of a vector observation: ball, then paddles over it."""
    img = np.empty((HEIGHT, WIDTH, 3), dtype=np.uint8)
    img[:] = BACKGROUND
    for (top, bottom, left, right), colour in _boxes(vector):
        img[top:bottom, left:right] = colour
    return img


def _area_matrix(n_out: int, n_in: int) -> np.ndarray:
    """(n_out, n_in) weights of area averaging: row i is the overlap of each source pixel with
    output pixel i's interval [i n_in / n_out, (i + 1) n_in / n_out), over its length."""
    edges = np.arange(n_out + 1) * (n_in / n_out)
    lo, hi = edges[:-1, None], edges[1:, None]
    px = np.arange(n_in)[None, :]
    overlap = np.clip(np.minimum(hi, px + 1) - np.maximum(lo, px), 0.0, None)
    return overlap / (n_in / n_out)


_AREA = _area_matrix(IMAGE_SIZE, HEIGHT)
_LUMA = np.array([0.299, 0.587, 0.114])


def _grey(colour: tuple[int, int, int]) -> float:
    return float(np.asarray(colour, dtype=np.float64) @ _LUMA)


def downsample(rgb: np.ndarray) -> np.ndarray:
    """Any 200 x 200 x 3 frame as a (64, 64, 1) grey uint8 frame: luma, then area means."""
    grey = rgb.astype(np.float64) @ _LUMA
    small = _AREA @ grey @ _AREA.T
    return np.rint(small).astype(np.uint8)[..., None]


def render_state(vector: np.ndarray) -> np.ndarray:
    """The observed (64, 64, 1) frame of a vector observation: ``downsample(render_rgb(v))``.

    Computed from the three rectangles alone (the background's area means are the background),
    a few small products instead of two 200 x 200 ones: the same sums in another order, so a
    value can differ from ``downsample``'s by rounding, never by more than one grey level.
    """
    background = _grey(BACKGROUND)
    small = np.full((IMAGE_SIZE, IMAGE_SIZE), background)
    boxes = _boxes(vector)
    for k, ((top, bottom, left, right), colour) in enumerate(boxes):
        if bottom <= top or right <= left:
            continue
        patch = np.full((bottom - top, right - left), _grey(colour) - background)
        for (t2, b2, l2, r2), _ in boxes[k + 1 :]:  # later rectangles paint over this one
            rows = slice(max(t2, top) - top, max(min(b2, bottom) - top, 0))
            cols = slice(max(l2, left) - left, max(min(r2, right) - left, 0))
            patch[rows, cols] = 0.0
        small += _AREA[:, top:bottom] @ patch @ _AREA[:, left:right].T
    return np.rint(small).astype(np.uint8)[..., None]


def register() -> None:
    for env_id, kwargs in (
        ("ilpo/Wimblepong-v0", {}),
        ("ilpo/WimblepongPixels-v0", {"pixels": True}),
        ("ilpo/WimblepongStochastic-v0", {"paddle_noise": STOCHASTIC_PADDLE_NOISE}),
    ):
        if env_id not in gym.registry:
            # gymnasium's EnvCreator protocol takes **kwargs only; a class is what it calls
            gym.register(id=env_id, entry_point=WimblepongEnv, kwargs=kwargs)  # type: ignore[arg-type]

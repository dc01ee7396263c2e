"""The paper's published numbers that code needs (not only the report): Tables 1 and 2.

Kept apart from ``ilpo.paper.claims`` so that the run config can resolve ``latents='paper'``
without importing the claim registry (which imports the sweep engine, which imports the
config)."""

from __future__ import annotations

PAPER_PONG = "ilpo/Wimblepong-v0"
"""The paper's Pong ("a custom environment ... available on github", A.1): its authors' lab's
two-player Wimblepong, written here from its rules (``ilpo.environments.wimblepong``)."""
PIXEL_PONG = "ilpo/WimblepongPixels-v0"
"""The paper's Pong from pixels: the same state drawn as frames."""
OUR_PONG = "ilpo/Pong-v0"
"""Our own two-player Pong (a taller paddle, a slower opponent, a constant ball speed): a
variant, not the paper's; it keeps the paper's Pong |Z| for ``latents='paper'``."""
OUR_PIXEL_PONG = "ilpo/PongPixels-v0"

#: Paper Table 1 (state-action, transition-action disparity; 5,000 states, deterministic expert).
PAPER_TABLE1: dict[str, tuple[float, float]] = {
    "Acrobot-v1": (0.99, 0.94),
    "CartPole-v1": (0.93, 0.003),
    "MountainCar-v0": (0.66, 0.61),
    "LunarLander-v3": (0.90, 0.42),
    PAPER_PONG: (0.99, 0.64),
}
#: Paper Table 2 (latent actions used for ILPO-MP), by (env, expert kind), vector environments:
#: the rows the expert-data analysis (C9) is compared with.
PAPER_TABLE2: dict[tuple[str, str], int] = {
    ("Acrobot-v1", "deterministic"): 19,
    ("CartPole-v1", "deterministic"): 2,
    ("MountainCar-v0", "deterministic"): 5,
    ("MountainCar-v0", "noisy"): 3,
    ("LunarLander-v3", "deterministic"): 12,
    (PAPER_PONG, "deterministic"): 6,
    (PAPER_PONG, "noisy"): 8,
}
#: All of Table 2, the pixel Pong rows included (the paper lists 6 and 8 there too).
PAPER_LATENTS: dict[tuple[str, str], int] = {
    **PAPER_TABLE2,
    (PIXEL_PONG, "deterministic"): 6,
    (PIXEL_PONG, "noisy"): 8,
    # our Pong variant with the paper's Pong |Z| (the sweeps recorded on it used these)
    **{
        (ours, kind): PAPER_TABLE2[(PAPER_PONG, kind)]
        for ours in (OUR_PONG, OUR_PIXEL_PONG)
        for kind in ("deterministic", "noisy")
    },
}


def paper_latents(env: str, expert: str) -> int | None:
    """|Z| the paper's experiments used for ILPO-MP on ``env`` with ``expert`` data (Table 2).

    Table 2 lists a noisy row only for MountainCar and Pong; elsewhere the environment's one
    (deterministic) row is the paper's |Z|. None for an environment Table 2 does not list."""
    return PAPER_LATENTS.get((env, expert), PAPER_LATENTS.get((env, "deterministic")))


def paper_latents_envs() -> list[str]:
    return sorted({env for env, _ in PAPER_LATENTS})

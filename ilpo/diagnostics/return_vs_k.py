"""The measured final return of ILPO-MP against k (issue 15): the shipped table that the
analysis page plots beside the Fig. 7 disparity curves.

``experiments/k_grid.py`` measures it, ``experiments/k_selection.py`` writes it to
``ilpo/assets/return_vs_k.json`` with these models, ``GET /api/analyses/return-vs-k`` serves it
with the same models. Pydantic only: the server imports this module.
"""

from __future__ import annotations

from importlib import resources

from pydantic import BaseModel, ConfigDict


class ReturnAtK(BaseModel):
    """ILPO-MP's final return at one k, over seeds (each seed: the mean over its remaps)."""

    model_config = ConfigDict(frozen=True)

    k: int
    seeds: int
    mean: float
    std: float | None
    seeds_collapsed: int


class ReturnVsK(BaseModel):
    """The measured final return against k of one (env, expert), ``experiments/k_grid.py``."""

    model_config = ConfigDict(frozen=True)

    env: str
    expert: str
    protocol: str
    """How it was measured, in words (seeds, remaps, budgets)."""
    points: list[ReturnAtK]
    paper_k: int | None
    selected_k: int | None
    """The k of ``--latents auto`` (the default criterion) on this env's recorded dataset."""
    choices: dict[str, int] = {}
    """Each action-free criterion's k on the recorded dataset."""
    expert_return: float | None = None
    random_return: float | None = None
    complete: bool
    """False while the experiment still runs (some k are missing)."""


class ReturnVsKTable(BaseModel):
    """``ilpo/assets/return_vs_k.json``: what the analysis page plots beside Fig. 7."""

    model_config = ConfigDict(frozen=True)

    version: int = 1
    winner: str
    """The criterion of ``--latents auto`` that this evidence supports."""
    entries: list[ReturnVsK]


def load_return_vs_k() -> ReturnVsKTable | None:
    """The shipped table (None when the package has none yet)."""
    asset = resources.files("ilpo") / "assets" / "return_vs_k.json"
    if not asset.is_file():
        return None
    return ReturnVsKTable.model_validate_json(asset.read_text(encoding="utf-8"))

"""/api/paper: the reproduction of the paper's claims (the dashboard's Paper page).

Reads the data ``experiments/reproduce.py`` writes (``Settings.reproduction_file``) and links
each sweep it read to the service's sweep of the same config, when there is one: then the
page links to that sweep's live page, otherwise to the committed result.
"""

from __future__ import annotations

from pathlib import Path

from fastapi import APIRouter, HTTPException
from pydantic import BaseModel, ConfigDict, ValidationError
from sqlmodel import col, select

from app.deps import StudioDep
from app.errors import ERRORS
from app.models import Sweep
from ilpo.paper.claims import Reproduction
from ilpo.sweeps.runner import SweepConfig

router = APIRouter(prefix="/api/paper", tags=["paper"])


class PaperSweep(BaseModel):
    """A sweep the reproduction read, and the service's sweep of the same config."""

    model_config = ConfigDict(frozen=True)

    key: str
    env: str
    protocol: str
    path: str
    """The committed result, relative to the repository root."""
    sweep_id: int | None = None
    """The newest service sweep whose config equals it (its name aside), if any."""


class PaperPage(BaseModel):
    model_config = ConfigDict(frozen=True)

    source: str
    """The file the reproduction was read from."""
    reproduction: Reproduction
    sweeps: list[PaperSweep]


_cache: dict[Path, tuple[float, Reproduction]] = {}


def read(path: Path) -> Reproduction:
    """The reproduction in ``path`` (parsed again only when the file changes)."""
    try:
        mtime = path.stat().st_mtime
    except OSError:
        raise HTTPException(
            404,
            f"no reproduction data at {path.name}: run `python experiments/reproduce.py "
            "--report-only` (or set ILPO_STUDIO_REPRODUCTION_FILE)",
        ) from None
    hit = _cache.get(path)
    if hit is not None and hit[0] == mtime:
        return hit[1]
    try:
        rep = Reproduction.model_validate_json(path.read_bytes())
    except (OSError, ValidationError, ValueError) as exc:
        raise HTTPException(
            404, f"{path.name} is not reproduction data: {str(exc)[:300]}"
        ) from None
    _cache[path] = (mtime, rep)
    return rep


def _unnamed(config: SweepConfig) -> SweepConfig:
    return config.model_copy(update={"name": None})


@router.get("", response_model=PaperPage, summary="The paper's claims, reproduced",
            responses=ERRORS(404))  # fmt: skip
def get_paper(studio: StudioDep) -> PaperPage:
    """Every claim of the paper with our verdict, the numbers behind it, the sweeps it read
    (linked to the service's sweep of the same config) and Table 1 / Table 2 beside the
    paper's, with the measured reasons they differ."""
    path = studio.settings.reproduction_file
    rep = read(path)
    wanted = {ref.key: _unnamed(ref.config) for ref in rep.sweeps}
    found: dict[str, int] = {}
    with studio.db.read() as s:
        rows = s.exec(select(Sweep).order_by(col(Sweep.id).desc())).all()
    for row in rows:
        try:
            config = _unnamed(SweepConfig.model_validate(row.config))
        except ValidationError:
            continue  # a sweep of an older schema links nowhere
        for key, want in wanted.items():
            if key not in found and config == want and row.id is not None:
                found[key] = row.id
    return PaperPage(
        source=path.name,  # never where the studio is installed
        reproduction=rep,
        sweeps=[
            PaperSweep(
                key=r.key, env=r.env, protocol=r.protocol, path=r.path, sweep_id=found.get(r.key)
            )
            for r in rep.sweeps
        ],
    )

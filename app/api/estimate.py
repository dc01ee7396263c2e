"""``POST /api/estimate``: what a run or a sweep would cost, before it starts (``app.estimate``).

The body is ``{"run": <RunConfig>, "runs": <seeds>}`` or ``{"sweep": <SweepConfig>}``, the
same bodies ``POST /api/runs`` and ``POST /api/sweeps`` take (422 with the same field errors,
under ``run`` or ``sweep``); nothing is created. The reply predicts worker time per phase from
the finished runs of the same environment on this server, says how many it rests on, and
falls back to the default calibration where there are none.
"""

from __future__ import annotations

from typing import Literal

from fastapi import APIRouter

from app.deps import StudioDep
from app.estimate import CostEstimate, EstimateRequest, PlannedJob, estimate, plan_run, plan_sweep
from app.queries import datasets as dataset_queries
from app.queries import throughput
from app.service import Studio
from ilpo.config import RunConfig
from ilpo.environments.registry import env_info

router = APIRouter(prefix="/api", tags=["runs"])


def _cached(studio: Studio, config: RunConfig) -> bool:
    """Whether the recording ``config`` needs is in the data directory's cache already."""
    if config.dataset is not None or config.noise == "paper":
        return False  # a file (no recording), or a noise only a calibration resolves
    from ilpo.data.datasets import cached_dataset_path

    try:
        return cached_dataset_path(config.dataset_config(), studio.settings.data_dir).is_file()
    except (OSError, ValueError):
        return False


def _file_size(studio: Studio, dataset: str | None) -> int | None:
    """Transitions of a dataset file the request names (None: a recording, or unknown)."""
    if dataset is None:
        return None
    path = studio.resolve_dataset(dataset)  # 422 outside the data directory
    rel = str(path.relative_to(studio.settings.data_dir.resolve()))
    record = dataset_queries.dataset_by_path(studio.db, rel)
    return record.size if record is not None else None


@router.post("/estimate", response_model=CostEstimate, summary="Estimate a run's or sweep's cost")
def estimate_cost(body: EstimateRequest, studio: StudioDep) -> CostEstimate:
    """Worker time per phase (dataset, clustering, pre-training, latent learning,
    remapping, evaluation, overhead), the worker-hours and the wall time on this server's
    workers, from the measured throughput of its finished runs of the same environment (and
    method and engine where there are such runs); ``confirm`` is true above the forms'
    threshold. Nothing is created."""
    jobs: list[PlannedJob]
    kind: Literal["run", "sweep"]
    if body.run is not None:
        run = body.run
        jobs = plan_run(
            run, body.runs, transitions=_file_size(studio, run.dataset), cached=_cached(studio, run)
        )
        env, kind = run.env, "run"
    else:
        assert body.sweep is not None  # the model checks one of the two is given
        sweep = body.sweep
        dataset = sweep.run.get("dataset")
        jobs = plan_sweep(
            sweep,
            transitions=_file_size(studio, None if dataset is None else str(dataset)),
            cached=lambda config: _cached(studio, config),
            pixels=env_info(sweep.env).pixels,
        )
        env, kind = sweep.env, "sweep"
    history = throughput.measured(studio.db, env)
    return estimate(
        kind,
        jobs,
        history,
        workers=studio.settings.max_workers,
        ahead=throughput.active_jobs(studio.db),
        pixels=env_info(env).pixels,
    )

"""What a run or a sweep will cost before it starts (issue 29): worker time per phase,
predicted from the measured throughput of the finished runs on this server.

Pure: ``estimate`` takes the planned jobs and the history (``Measured`` records, read by
``app.queries.throughput``) and returns a ``CostEstimate``; the route (``app.api.estimate``)
plans the jobs from the request. The request and reply models are shared by the route, the
dashboard's forms and the tests.

**Work per phase** of a job that trains S members together (a single run: S = 1; a sweep's
group: S = its seeds, trained as one batched ensemble), N transitions:

| phase | work (unit) | when |
| --- | --- | --- |
| dataset | N (transitions recorded) | 0 when the recording is cached, or a dataset file |
| clustering | (N / 1000)^2 (Ward, about quadratic in N) | ILPO-MP, guided, or \\|Z\\| = auto |
| pretrain | S x epochs x ceil(N / batch) (gradient steps) | ILPO-MP and guided |
| latent | S x epochs x ceil(N / batch) (gradient steps) | always |
| remap | S x repeats x steps (environment steps) | always |
| eval | S x repeats x final_episodes (episodes) | always |
| overhead | 1 (job): worker start, model saving | always |

The dataset and clustering phases run once per job, whatever S. A sweep's groups that share a
recording record it once (the first); the others find it cached.

**Rates** are work per second pooled over the matching finished runs (sum of work over sum of
seconds, so long runs weigh more than tiny ones, whose fixed costs dominate). A phase takes
the first level that has measured runs: the same environment, method and engine (single or
batched); the same environment and engine, any method; the same environment, any engine
(scaled by the calibration's speed-up of that engine over the other: a batched group of S
seeds trains about twice as fast per seed as S single runs).
Without any it falls back to ``DEFAULT_RATES`` (a calibration of this project's development
machine, ``bench/calibrate_estimate.py``), and the reply says so. Each phase's ``basis`` and
``runs`` say where its rate came from. Every other environment's throughput differs (obs
size, episode lengths), so history of other environments is never used.

**Wall time**: the jobs in submission order on ``workers`` parallel workers (each job on the
first free one, as the supervisor starts the oldest queued job), from an empty queue;
``ahead`` says how many jobs are queued or running already.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from app.wire import exactly_one
from ilpo.config import MODE_PRIOR_METHODS, RunConfig
from ilpo.sweeps.config import SweepConfig

Phase = Literal["dataset", "clustering", "pretrain", "latent", "remap", "eval", "overhead"]
PHASES: tuple[Phase, ...] = (
    "dataset",
    "clustering",
    "pretrain",
    "latent",
    "remap",
    "eval",
    "overhead",
)
TIMED: tuple[Phase, ...] = PHASES[:-1]
"""The phases of ``summary.timings`` (``ilpo.running.pipeline.PhaseTimer``)."""
UNITS: dict[Phase, str] = {
    "dataset": "transitions",
    "clustering": "(k transitions)^2",
    "pretrain": "gradient steps",
    "latent": "gradient steps",
    "remap": "environment steps",
    "eval": "episodes",
    "overhead": "jobs",
}
ENGINE_PHASES = frozenset({"pretrain", "latent", "remap", "eval", "overhead"})
"""Phases whose speed depends on the engine (single run or batched ensemble)."""

Engine = Literal["single", "batched"]
Basis = Literal["measured", "other-methods", "other-engine", "default", "none"]

DEFAULT_RATES: dict[Engine, dict[Phase, float]] = {
    "single": {
        "dataset": 7000.0,
        "clustering": 275.0,
        "pretrain": 200.0,
        "latent": 285.0,
        "remap": 165.0,
        "eval": 8.5,
        "overhead": 0.1,
    },
    "batched": {
        "dataset": 7000.0,
        "clustering": 275.0,
        "pretrain": 880.0,
        "latent": 580.0,
        "remap": 280.0,
        "eval": 12.0,
        "overhead": 0.1,
    },
}
"""Work per second where no finished run of the environment measured a phase: a calibration
of the development machine (2 shared CPU cores at a load of 4-5) by
``bench/calibrate_estimate.py``: CartPole ILPO-MP, 5,000 transitions, 4 + 6 epochs, 1,000
remapping steps; a single run, then a group of 4 seeds. ``overhead`` is jobs per second: 10 s a
job outside its phases (a worker's start and imports took 3 s at that load, 14-17 s through
the service at a load of 12-16). The machine's load moves every rate (2-3x slower at a load of
12-16), and evaluation depends on episode lengths (a good CartPole policy plays 500 steps):
the history of finished runs, which measured this machine as it is, replaces these wherever
there is one."""

CONFIRM_WORKER_HOURS = 1.0
"""The forms ask before starting what costs more worker time than this..."""
CONFIRM_MEMBERS = 12
"""...or more runs than this (the sweep form's count, issue 29 item 8)."""

HISTORY_LIMIT = 300
"""Newest finished runs of an environment read for its rates."""


# ----------------------------------------------------------------------------- API models


class EstimateRequest(BaseModel):
    """One of ``run`` (with ``runs``: one run per seed, as the New-run form submits them) or
    ``sweep`` (a ``POST /api/sweeps`` body)."""

    model_config = ConfigDict(extra="forbid", json_schema_extra=exactly_one("run", "sweep"))

    run: RunConfig | None = None
    runs: Annotated[int, Field(ge=1, le=100)] = 1
    """Separate runs of ``run`` (its seeds), each a job of its own."""
    sweep: SweepConfig | None = None

    @model_validator(mode="after")
    def _one(self) -> EstimateRequest:
        if (self.run is None) == (self.sweep is None):
            raise ValueError("give either run or sweep")
        return self


class PhaseEstimate(BaseModel):
    phase: Phase
    seconds: float
    """Worker seconds of this phase over every job of the request."""
    work: float
    unit: str
    rate: float | None
    """Work per second used (None: no work)."""
    basis: Basis
    """measured: finished runs of the same environment, method and engine; other-methods:
    same environment and engine; other-engine: same environment; default: the calibration
    (``DEFAULT_RATES``); none: nothing to do."""
    runs: int
    """Finished runs behind the rate (0 for the default)."""


class JobEstimate(BaseModel):
    label: str
    """The run, or the sweep group's key."""
    members: int
    engine: Engine
    seconds: float
    phases: list[PhaseEstimate]


class CostEstimate(BaseModel):
    kind: Literal["run", "sweep"]
    members: int
    """Runs the request creates."""
    jobs: int
    """Worker jobs: one per run, one per sweep group."""
    worker_seconds: float
    worker_hours: float
    wall_seconds: float
    """With ``workers`` parallel workers from an empty queue."""
    workers: int
    ahead: int
    """Jobs queued or running now, which start first."""
    based_on: int
    """Distinct finished runs behind the measured rates (0: the default calibration only)."""
    default_phases: list[Phase]
    """Phases with work that fell back to ``DEFAULT_RATES``."""
    phases: list[PhaseEstimate]
    """Per phase over all jobs (basis and runs: the first job's that has work in it)."""
    job_estimates: list[JobEstimate]
    confirm: bool
    """Above a threshold: the forms ask before starting."""
    confirm_worker_hours: float = CONFIRM_WORKER_HOURS
    confirm_members: int = CONFIRM_MEMBERS
    notes: list[str] = []
    """Caveats (e.g. a pixel environment estimated from the vector calibration)."""
    summary: str
    """The estimate in one sentence (and its notes)."""


# ----------------------------------------------------------------------------- work


@dataclass(frozen=True)
class Budget:
    """What a phase's work depends on, read from a run config (validated or stored JSON)."""

    method: str
    transitions: int
    latents_auto: bool
    pretrain_epochs: int
    pretrain_batch: int
    latent_epochs: int
    latent_batch: int
    remap_steps: int
    repeats: int
    final_episodes: int

    @classmethod
    def of(cls, config: RunConfig | Mapping[str, Any], transitions: int | None = None) -> Budget:
        data = config.model_dump() if isinstance(config, RunConfig) else dict(config)
        base = RunConfig.model_construct()  # the defaults, for keys a stored config lacks

        def get(group: str, key: str, default: Any) -> int:
            value = (data.get(group) or {}).get(key, default)
            return int(value)

        return cls(
            method=str(data.get("method", base.method)),
            transitions=int(transitions or data.get("dataset_size", base.dataset_size)),
            latents_auto=data.get("latents") == "auto",
            pretrain_epochs=get("pretrain", "epochs", base.pretrain.epochs),
            pretrain_batch=max(1, get("pretrain", "batch_size", base.pretrain.batch_size)),
            latent_epochs=get("latent", "epochs", base.latent.epochs),
            latent_batch=max(1, get("latent", "batch_size", base.latent.batch_size)),
            remap_steps=get("remap", "steps", base.remap.steps),
            repeats=get("remap", "repeats", base.remap.repeats),
            final_episodes=get("remap", "final_episodes", base.remap.final_episodes),
        )

    def work(self, members: int, recorded: bool) -> dict[Phase, float]:
        """Work per phase of a job training ``members`` of this budget (recorded: the job
        records its dataset; otherwise the dataset phase has no work)."""
        n, s = self.transitions, members
        prior = self.method in MODE_PRIOR_METHODS
        return {
            "dataset": float(n) if recorded else 0.0,
            "clustering": (n / 1000) ** 2 if prior or self.latents_auto else 0.0,
            "pretrain": float(s * self.pretrain_epochs * math.ceil(n / self.pretrain_batch))
            if prior
            else 0.0,
            "latent": float(s * self.latent_epochs * math.ceil(n / self.latent_batch)),
            "remap": float(s * self.repeats * self.remap_steps),
            "eval": float(s * self.repeats * self.final_episodes),
            "overhead": 1.0,
        }


# ----------------------------------------------------------------------------- history


@dataclass(frozen=True)
class Measured:
    """One finished job's measured phases: a single run, or a group's (its members' shared
    ``timings``, counted once)."""

    env: str
    method: str
    engine: Engine
    members: int
    budget: Budget
    recorded: bool
    """It recorded its dataset (the ``recorded N transitions`` event), so its dataset phase
    measures recording."""
    seconds: Mapping[str, float]
    """Wall seconds per phase (``summary.timings``; ``overhead``: the job's wall time
    outside the timed phases, when known)."""
    run_ids: tuple[int, ...] = ()

    def work(self) -> dict[Phase, float]:
        return self.budget.work(self.members, self.recorded)


@dataclass(frozen=True)
class Rate:
    value: float | None
    basis: Basis
    runs: int
    run_ids: frozenset[int] = field(default_factory=frozenset)


def pooled_rate(records: Iterable[Measured], phase: Phase) -> tuple[float, frozenset[int]] | None:
    """Sum of work / sum of seconds of ``phase`` over the records that measured it."""
    work = seconds = 0.0
    ids: set[int] = set()
    for record in records:
        w = record.work()[phase]
        t = record.seconds.get(phase)
        if w <= 0 or t is None or t <= 0:
            continue
        work += w
        seconds += t
        ids.update(record.run_ids)
    if seconds <= 0:
        return None
    return work / seconds, frozenset(ids)


def rate_for(
    history: Sequence[Measured], env: str, method: str, engine: Engine, phase: Phase
) -> Rate:
    """The first level with measured runs (module docstring), else the default."""
    same_env = [r for r in history if r.env == env]
    engine_bound = phase in ENGINE_PHASES
    levels: list[tuple[Basis, list[Measured]]] = [
        (
            "measured",
            [
                r
                for r in same_env
                if r.method == method and (r.engine == engine or not engine_bound)
            ],
        ),
        ("other-methods", [r for r in same_env if r.engine == engine or not engine_bound]),
    ]
    if engine_bound:
        levels.append(("other-engine", same_env))
    for basis, records in levels:
        found = pooled_rate(records, phase)
        if found is not None:
            value, ids = found
            if basis == "other-engine":  # the calibration's batched-vs-single speed-up
                other: Engine = "single" if engine == "batched" else "batched"
                value *= DEFAULT_RATES[engine][phase] / DEFAULT_RATES[other][phase]
            return Rate(value, basis, len(ids), ids)
    return Rate(DEFAULT_RATES[engine][phase], "default", 0)


# ----------------------------------------------------------------------------- planning


@dataclass(frozen=True)
class PlannedJob:
    """A worker job to estimate: a run (members 1, single) or a sweep group."""

    label: str
    env: str
    method: str
    engine: Engine
    members: int
    budget: Budget
    recorded: bool
    """It records its dataset (no cache, no file, and no earlier job of the request does)."""


def schedule(durations: Sequence[float], workers: int) -> float:
    """Makespan of ``durations`` started in order, each on the first free worker."""
    lanes = [0.0] * max(1, workers)
    for d in durations:
        i = lanes.index(min(lanes))
        lanes[i] += d
    return max(lanes) if durations else 0.0


def estimate(
    kind: Literal["run", "sweep"],
    jobs: Sequence[PlannedJob],
    history: Sequence[Measured],
    *,
    workers: int,
    ahead: int = 0,
    pixels: bool = False,
) -> CostEstimate:
    """The cost of ``jobs`` from ``history``; ``pixels``: an image environment (the default
    calibration is a vector one: said so where it is used)."""
    job_estimates: list[JobEstimate] = []
    totals: dict[Phase, dict[str, Any]] = {}
    used: set[int] = set()
    defaults: list[Phase] = []
    for job in jobs:
        work = job.budget.work(job.members, job.recorded)
        phases = []
        for phase in PHASES:
            w = work[phase]
            if w <= 0:
                phases.append(
                    PhaseEstimate(
                        phase=phase,
                        seconds=0.0,
                        work=0.0,
                        unit=UNITS[phase],
                        rate=None,
                        basis="none",
                        runs=0,
                    )
                )
                continue
            rate = rate_for(history, job.env, job.method, job.engine, phase)
            assert rate.value is not None and rate.value > 0
            used.update(rate.run_ids)
            if rate.basis == "default" and phase not in defaults:
                defaults.append(phase)
            phases.append(
                PhaseEstimate(
                    phase=phase,
                    seconds=w / rate.value,
                    work=w,
                    unit=UNITS[phase],
                    rate=rate.value,
                    basis=rate.basis,
                    runs=rate.runs,
                )
            )
        for p in phases:
            total = totals.setdefault(p.phase, {"seconds": 0.0, "work": 0.0, "first": None})
            total["seconds"] += p.seconds
            total["work"] += p.work
            if total["first"] is None and p.work > 0:
                total["first"] = p
        job_estimates.append(
            JobEstimate(
                label=job.label,
                members=job.members,
                engine=job.engine,
                seconds=sum(p.seconds for p in phases),
                phases=phases,
            )
        )
    phase_totals = []
    for phase in PHASES:
        total = totals.get(phase, {"seconds": 0.0, "work": 0.0, "first": None})
        first: PhaseEstimate | None = total["first"]
        phase_totals.append(
            PhaseEstimate(
                phase=phase,
                seconds=total["seconds"],
                work=total["work"],
                unit=UNITS[phase],
                rate=first.rate if first else None,
                basis=first.basis if first else "none",
                runs=first.runs if first else 0,
            )
        )
    worker_seconds = sum(j.seconds for j in job_estimates)
    members = sum(j.members for j in jobs)
    wall = schedule([j.seconds for j in job_estimates], workers)
    hours = worker_seconds / 3600
    confirm = hours > CONFIRM_WORKER_HOURS or members > CONFIRM_MEMBERS
    notes = []
    if pixels and defaults:
        notes.append(
            "The default calibration is CartPole's: image environments train far slower, so "
            "this is a lower bound until a run of this environment has finished here."
        )
    text = summary_text(
        kind, members, len(jobs), worker_seconds, wall, workers, ahead, len(used), defaults, jobs
    )
    return CostEstimate(
        kind=kind,
        members=members,
        jobs=len(jobs),
        worker_seconds=worker_seconds,
        worker_hours=hours,
        wall_seconds=wall,
        workers=workers,
        ahead=ahead,
        based_on=len(used),
        default_phases=defaults,
        phases=phase_totals,
        job_estimates=job_estimates,
        confirm=confirm,
        notes=notes,
        summary=" ".join([text, *notes]),
    )


def duration(seconds: float) -> str:
    """``45 s``, ``12 min``, ``2.4 h``."""
    if seconds < 90:
        return f"{max(1, round(seconds))} s"
    if seconds < 90 * 60:
        return f"{round(seconds / 60)} min"
    return f"{seconds / 3600:.1f} h"


def summary_text(
    kind: str,
    members: int,
    jobs: int,
    worker_seconds: float,
    wall: float,
    workers: int,
    ahead: int,
    based_on: int,
    defaults: Sequence[Phase],
    planned: Sequence[PlannedJob],
) -> str:
    runs = f"{members} run{'s' if members != 1 else ''}"
    if kind == "sweep":
        runs += f" in {jobs} group{'s' if jobs != 1 else ''}"
    hours = worker_seconds / 3600
    cost = f"about {duration(worker_seconds)} of worker time"
    if hours >= 0.1:
        cost += f" ({hours:.1f} worker-hours)"
    lanes = (
        f", {duration(wall)} on {workers} worker{'s' if workers != 1 else ''}" if jobs > 1 else ""
    )
    queue = f" after the {ahead} job{'s' if ahead != 1 else ''} ahead" if ahead else ""
    envs = sorted({p.env for p in planned})
    where = ", ".join(envs)
    if based_on and defaults:
        basis = (
            f"from {based_on} finished run{'s' if based_on != 1 else ''} of {where} on this "
            f"server; {', '.join(defaults)} from the default calibration"
        )
    elif based_on:
        runs_of = f"{based_on} finished run{'s' if based_on != 1 else ''}"
        basis = f"from {runs_of} of {where} on this server"
    else:
        basis = f"from the default calibration (no finished run of {where} on this server yet)"
    return f"{runs}: {cost}{lanes}{queue}, {basis}."


def _recording_key(config: RunConfig) -> tuple[Any, ...]:
    noise = config.noise if config.expert == "noisy" else None
    return (config.env, config.expert, noise, config.dataset_size, config.dataset_seed)


def plan_run(
    config: RunConfig, runs: int, *, transitions: int | None = None, cached: bool = False
) -> list[PlannedJob]:
    """``runs`` single runs of ``config`` (one per seed): the first records the dataset unless
    it is cached or a file (``transitions``: the file's size), the others find it cached."""
    budget = Budget.of(config, transitions)
    records = config.dataset is None and not cached
    return [
        PlannedJob(
            label=f"seed {config.seed + i}" if runs > 1 else "run",
            env=config.env,
            method=config.method,
            engine="single",
            members=1,
            budget=budget,
            recorded=records and i == 0,
        )
        for i in range(runs)
    ]


def plan_sweep(
    config: SweepConfig,
    *,
    transitions: int | None = None,
    cached: Callable[[RunConfig], bool] = lambda _: False,
    pixels: bool = False,
) -> list[PlannedJob]:
    """One job per group, its seeds trained as one batched ensemble (a pixel environment's
    members one by one: ``single``); a recording is made by the first group that needs it."""
    planned: list[PlannedJob] = []
    recorded: set[tuple[Any, ...]] = set()
    for group in config.groups():
        run = group.config
        key = _recording_key(run)
        records = run.dataset is None and key not in recorded and not cached(run)
        recorded.add(key)
        planned.append(
            PlannedJob(
                label=group.key,
                env=run.env,
                method=run.method,
                engine="single" if pixels else "batched",
                members=len(group.seeds),
                budget=Budget.of(run, transitions),
                recorded=records,
            )
        )
    return planned

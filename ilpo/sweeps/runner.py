"""The paper's protocol as one object (Sec. 5, Figs. 5, 8): a sweep.

A sweep is an environment, a set of methods, expert kinds (with noise), seeds, remaps per
latent policy and the run-config overrides they share. It expands into *groups*, one per
(method, expert, |Z|): a ``RunConfig`` and the seeds that run it (``ilpo.running.group.run_group``
trains a group at once). ``aggregate`` turns the members' records into the figures of the
paper: mean, std and 95% t-interval of the final return, the normalized score, the number
of seeds collapsed, and mean +- std curves of the return against environment steps and of
the unique latent actions per batch.

``run_sweep`` is ``ilpo sweep``: a pool of worker processes, each taking whole groups; every
member writes into ``DIR/<group>/seed-<s>/`` and ``DIR/sweep.json`` is rewritten (atomically)
as groups finish. Resuming skips the members whose ``summary.json`` says succeeded. One sweep
process at a time holds a directory (``LOCK_FILE``): a second one would delete, as unfinished,
the members the first is training.

This module is the library's: the service builds the same records from its database.
"""

from __future__ import annotations

import fcntl
import json
import logging
import math
import os
import shutil
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from contextlib import contextmanager
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from ilpo.atomic import write_atomic
from ilpo.config import (
    MODE_PRIOR_METHODS,
    ExpertKind,
    FrozenConfig,
    Latents,
    Method,
    RunConfig,
)
from ilpo.summary import (
    SUMMARY_FILE,
    CollapseVerdict,
    RunSummary,
    normalized_score,
    summary_on_disk,
)

log = logging.getLogger(__name__)

SWEEP_VERSION = 1
CURVE_POINTS = 200
"""Most points a member's unique-latents curve keeps in sweep.json (bucket means)."""


DEFAULT_LATENTS: dict[str, Latents] = {"ilpo": None, "ilpo-mp": "auto", "guided": "auto"}
"""|Z| per method as in the paper: the number of actions for ILPO, the selected k otherwise."""

OWNED_FIELDS = ("env", "method", "expert", "noise", "seed", "latents")
"""RunConfig fields the sweep sets itself (not allowed in its ``run`` overrides)."""

DEFAULT_NOISE = 0.2
DEFAULT_METHODS: tuple[Method, ...] = ("ilpo", "ilpo-mp")
"""The methods a sweep compares unless told otherwise."""

LOCK_FILE = ".sweep.lock"
"""Held (``flock``) by the process running a sweep directory; the kernel drops it on exit."""


class SweepError(ValueError):
    """A sweep that cannot run as asked (one line for the CLI, 422 for the service)."""


# ----------------------------------------------------------------------------- config


class ExpertSpec(FrozenConfig):
    """One kind of demonstrations: the expert's mode, or the noisy expert with its noise."""

    kind: ExpertKind
    """deterministic: the mode of the shipped expert's policy; noisy: a uniform random action
    with probability ``noise``."""
    noise: Annotated[float, Field(ge=0, le=1)] = DEFAULT_NOISE
    """Random-action probability of the noisy expert (ignored for the deterministic one)."""

    @model_validator(mode="before")
    @classmethod
    def _parse(cls, value: Any) -> Any:
        # "noisy", "noisy:0.3" or "deterministic" (the CLI's words)
        if isinstance(value, str):
            kind, _, noise = value.strip().partition(":")
            out: dict[str, Any] = {"kind": kind}
            if noise:
                try:
                    out["noise"] = float(noise)
                except ValueError:
                    raise ValueError(f"expert {value!r}: noise must be a number") from None
            return out
        return value

    @property
    def label(self) -> str:
        """Directory and table name: deterministic, noisy, or noisy0.3 for another noise."""
        if self.kind == "deterministic" or self.noise == DEFAULT_NOISE:
            return self.kind
        return f"noisy{self.noise:g}"


class SweepConfig(FrozenConfig):
    """A whole protocol: every (method, expert, |Z|) group over the same seeds."""

    name: Annotated[str, Field(max_length=200)] | None = None
    """Display name."""
    env: str = "CartPole-v1"
    """Gymnasium environment id of every member."""
    methods: Annotated[list[Method], Field(min_length=1)] = Field(
        default_factory=lambda: list(DEFAULT_METHODS)
    )
    """Methods to compare (ilpo, ilpo-mp, guided)."""
    experts: Annotated[list[ExpertSpec], Field(min_length=1)] = Field(
        default_factory=lambda: [ExpertSpec(kind="deterministic"), ExpertSpec(kind="noisy")]
    )
    """Expert kinds of the demonstrations: 'deterministic', 'noisy' or 'noisy:<noise>'."""
    seeds: int | list[int] = 12
    """A count (seeds 0 .. n-1; the paper ran 12) or an explicit list of training seeds."""
    remaps: Annotated[int, Field(ge=1, le=100)] = 25
    """Independent remappings per latent policy (``remap.repeats``; the paper ran 25)."""
    latents: dict[Method, Latents | list[Latents]] = Field(default_factory=dict)
    """|Z| per method (a value or a list: one group each); a method not named takes the
    paper's: the number of actions for ILPO, the selected k ('auto') for ILPO-MP and guided."""
    run: dict[str, Any] = Field(default_factory=dict)
    """The RunConfig fields every member shares (budgets, dataset size, ...), nested as in a
    run's config; env, method, expert, noise, seed, latents and remap.repeats are the sweep's."""

    @field_validator("env")
    @classmethod
    def _known_env(cls, value: str) -> str:
        from ilpo.environments.registry import check_env_id

        check_env_id(value)
        return value

    @field_validator("methods")
    @classmethod
    def _unique_methods(cls, value: list[str]) -> list[str]:
        if len(set(value)) != len(value):
            raise ValueError("a method is listed twice")
        return value

    @field_validator("experts")
    @classmethod
    def _unique_experts(cls, value: list[ExpertSpec]) -> list[ExpertSpec]:
        labels = [e.label for e in value]
        if len(set(labels)) != len(labels):
            raise ValueError("an expert is listed twice")
        return value

    @field_validator("seeds", mode="before")
    @classmethod
    def _parse_seeds(cls, value: Any) -> Any:
        # "12" is a count; "0,3,5" a list (the CLI's and the form's words)
        if isinstance(value, str):
            text = value.strip()
            try:
                if "," in text:
                    return [int(s) for s in text.split(",") if s.strip()]
                return int(text)
            except ValueError:
                raise ValueError("a count or a comma-separated list of integers") from None
        return value

    @field_validator("seeds")
    @classmethod
    def _unique_seeds(cls, value: int | list[int]) -> int | list[int]:
        if isinstance(value, int) and not 1 <= value <= 1000:
            raise ValueError("the number of seeds must be between 1 and 1000")
        if isinstance(value, list):
            if any(not 0 <= s <= 2**31 - 1 for s in value):
                raise ValueError("a seed must be between 0 and 2**31 - 1")
            if not value:
                raise ValueError("the list of seeds is empty")
            if len(set(value)) != len(value):
                raise ValueError("a seed is listed twice")
        return value

    @field_validator("latents", mode="before")
    @classmethod
    def _parse_latents(cls, value: Any) -> Any:
        if isinstance(value, dict):  # the empty string of a form means the method's default
            return {k: (None if v == "" else v) for k, v in value.items()}
        return value

    @model_validator(mode="after")
    def _check(self) -> SweepConfig:
        owned = [k for k in OWNED_FIELDS if k in self.run]
        if owned:
            raise ValueError(f"run: {', '.join(owned)} are set by the sweep, not by its overrides")
        if isinstance(self.run.get("remap"), dict) and "repeats" in self.run["remap"]:
            raise ValueError("run: remap.repeats is the sweep's 'remaps'")
        for method, values in self.latents.items():
            if method not in self.methods:
                raise ValueError(f"latents: {method} is not one of the sweep's methods")
            if isinstance(values, list) and not values:
                raise ValueError(f"latents: the list of {method} is empty")
        if self.run.get("dataset") is None:
            from ilpo.environments.registry import expert_key

            if expert_key(self.env) is None:
                needs = [m for m in self.methods if m in MODE_PRIOR_METHODS]
                what = (
                    f"{', '.join(needs)} need{'s' if len(needs) == 1 else ''} data for the mode "
                    "prior"
                    if needs
                    else "every method needs demonstrations"
                )
                raise ValueError(
                    f"{self.env} has no shipped expert to record demonstrations from and no "
                    f"run.dataset is given: {what}"
                )
        # Every group's RunConfig must validate: bad overrides fail here, not in a worker.
        self.groups()
        return self

    # ------------------------------------------------------------------ expansion

    @property
    def seed_list(self) -> list[int]:
        return list(range(self.seeds)) if isinstance(self.seeds, int) else list(self.seeds)

    def latents_of(self, method: str) -> list[Latents]:
        value = self.latents.get(method, DEFAULT_LATENTS[method])  # type: ignore[call-overload]
        return list(value) if isinstance(value, list) else [value]

    def groups(self) -> list[Group]:
        """One group per (method, expert, |Z|), in the order of the lists."""
        out = []
        for method in self.methods:
            zs = self.latents_of(method)
            for expert in self.experts:
                for z in zs:
                    key = f"{method}-{expert.label}" + (
                        f"-z{z or 'actions'}" if len(zs) > 1 else ""
                    )
                    out.append(
                        Group(
                            key=key,
                            method=method,
                            expert=expert,
                            latents=z,
                            config=self.run_config(method, expert, z),
                            seeds=self.seed_list,
                        )
                    )
        return out

    def run_config(self, method: str, expert: ExpertSpec, latents: Latents) -> RunConfig:
        values: dict[str, Any] = json.loads(json.dumps(self.run))  # a deep copy
        values.update(
            env=self.env,
            method=method,
            expert=expert.kind,
            noise=expert.noise,
            latents=latents,
            seed=0,
        )
        values.setdefault("remap", {})
        values["remap"]["repeats"] = self.remaps
        try:
            return RunConfig.model_validate(values)
        except ValidationError as exc:
            first = exc.errors()[0]
            loc = ".".join(str(p) for p in first["loc"])
            msg = str(first["msg"]).removeprefix("Value error, ")
            raise ValueError(f"run.{loc}: {msg}" if loc else msg) from None

    @property
    def n_members(self) -> int:
        return len(self.groups()) * len(self.seed_list)


class Group(BaseModel):
    """The members of one (method, expert, |Z|): one RunConfig (seed 0), several seeds."""

    model_config = ConfigDict(frozen=True)

    key: str
    """Its directory and table name: ``<method>-<expert>`` (``-z<k>`` with several |Z|)."""
    method: Method
    expert: ExpertSpec
    latents: Latents
    config: RunConfig
    seeds: list[int]

    def member_config(self, seed: int) -> RunConfig:
        return self.config.model_copy(update={"seed": int(seed)})

    def member_dir(self, root: Path, seed: int) -> Path:
        return Path(root) / self.key / f"seed-{seed}"


def groups(config: SweepConfig) -> list[Group]:
    return config.groups()


# ----------------------------------------------------------------------------- records

MemberStatus = Literal[
    "pending", "queued", "running", "succeeded", "stopped", "failed", "cancelled", "crashed"
]


class Curve(BaseModel):
    model_config = ConfigDict(frozen=True)

    steps: list[int] = []
    values: list[float] = []


class UniqueLatents(BaseModel):
    """The member's unique latent actions per batch (Fig. 1b), summarised and downsampled."""

    model_config = ConfigDict(frozen=True)

    points: int
    """Logged points (each the mean over ``log_every`` batches)."""
    mean: float | None = None
    final: float | None = None
    min: float | None = None
    curve: Curve = Curve()
    """At most ``CURVE_POINTS`` bucket means against the latent learning step."""


class MemberRecord(BaseModel):
    """One seed of one group: its outcome as sweep.json and ``GET /api/sweeps/{id}`` show it."""

    model_config = ConfigDict(frozen=True)

    group: str
    method: str
    expert: str
    """The expert's label (deterministic, noisy, noisy0.3)."""
    seed: int
    status: MemberStatus
    run_id: int | None = None
    """The service's run of this member (None for ``ilpo sweep``)."""
    error: str | None = None
    latents: int | None = None
    final_return: float | None = None
    """Mean over every remapping's final episodes."""
    final_returns: list[float] = []
    """One final return per remapping of the latent policy (``remaps`` of them)."""
    expert_return: float | None = None
    random_return: float | None = None
    normalized_score: float | None = None
    collapse: CollapseVerdict | None = None
    unique_latents: UniqueLatents | None = None
    return_curve: Curve = Curve()
    """Return against environment steps of remapping (mean over the remappings)."""


class Stat(BaseModel):
    """Mean, sample std and the 95% t-interval of the mean over seeds."""

    model_config = ConfigDict(frozen=True)

    n: int
    mean: float
    std: float | None = None
    """Sample standard deviation (ddof 1); None for one seed."""
    ci95: tuple[float, float] | None = None
    """mean +- t(0.975, n-1) * std / sqrt(n); None for one seed."""


class Band(BaseModel):
    """Mean +- std across seeds at each step (``n``: seeds with a value there)."""

    model_config = ConfigDict(frozen=True)

    steps: list[int] = []
    mean: list[float] = []
    std: list[float] = []
    n: list[int] = []


class GroupAggregate(BaseModel):
    model_config = ConfigDict(frozen=True)

    group: str
    method: str
    expert: str
    expert_kind: str
    noise: float
    latents: list[int]
    """The distinct |Z| of its finished members (one value unless 'auto' chose differently)."""
    seeds: int
    finished: int
    """Members that succeeded (the statistics are over them)."""
    final_return: Stat | None = None
    expert_return: float | None = None
    """Mean of the members' expert references (the demonstrator's return)."""
    random_return: float | None = None
    normalized_score: float | None = None
    """(mean final return - random) / (expert - random)."""
    seeds_collapsed: int = 0
    """Finished members whose latent policy was still collapsed at the end."""
    return_curve: Band = Band()
    unique_latents: Band = Band()


SweepStatus = Literal["queued", "running", "succeeded", "failed", "cancelled", "crashed"]


class SweepSummary(BaseModel):
    """``sweep.json``: every member and the aggregates per (method, expert, |Z|)."""

    model_config = ConfigDict(frozen=True)

    version: int = SWEEP_VERSION
    status: SweepStatus
    config: SweepConfig
    members: list[MemberRecord]
    groups: list[GroupAggregate]
    updated_at: float = Field(default_factory=time.time)


# ----------------------------------------------------------------------------- statistics


def t_quantile(n: int, q: float = 0.975) -> float:
    from scipy.stats import t

    return float(t.ppf(q, n - 1))


def stat(values: Sequence[float]) -> Stat | None:
    xs = [float(v) for v in values if v is not None and math.isfinite(v)]
    if not xs:
        return None
    n, mean = len(xs), float(np.mean(xs))
    if n == 1:
        return Stat(n=1, mean=mean)
    std = float(np.std(xs, ddof=1))
    half = t_quantile(n) * std / math.sqrt(n)
    return Stat(n=n, mean=mean, std=std, ci95=(mean - half, mean + half))


def band(curves: Iterable[Curve]) -> Band:
    """Mean +- std over the curves at every step any of them has (no interpolation: members
    of a group log at the same steps)."""
    at: dict[int, list[float]] = {}
    for curve in curves:
        for step, value in zip(curve.steps, curve.values, strict=True):
            if value is not None and math.isfinite(value):
                at.setdefault(int(step), []).append(float(value))
    steps = sorted(at)
    return Band(
        steps=steps,
        mean=[float(np.mean(at[s])) for s in steps],
        std=[float(np.std(at[s], ddof=1)) if len(at[s]) > 1 else 0.0 for s in steps],
        n=[len(at[s]) for s in steps],
    )


def downsample(points: Sequence[tuple[int, float]], limit: int = CURVE_POINTS) -> Curve:
    """At most ``limit`` bucket means of consecutive points (each at its bucket's last step)."""
    points = [(int(s), float(v)) for s, v in points if v is not None]
    if len(points) <= limit:
        return Curve(steps=[s for s, _ in points], values=[v for _, v in points])
    size = math.ceil(len(points) / limit)
    steps, values = [], []
    for start in range(0, len(points), size):
        chunk = points[start : start + size]
        steps.append(chunk[-1][0])
        values.append(float(np.mean([v for _, v in chunk])))
    return Curve(steps=steps, values=values)


def unique_latents_of(points: Sequence[tuple[int, float]]) -> UniqueLatents:
    values = [float(v) for _, v in points if v is not None]
    if not values:
        return UniqueLatents(points=0)
    return UniqueLatents(
        points=len(values),
        mean=float(np.mean(values)),
        final=values[-1],
        min=min(values),
        curve=downsample(points),
    )


def member_record(
    group: Group,
    seed: int,
    status: MemberStatus,
    summary: RunSummary | None = None,
    unique: Sequence[tuple[int, float]] = (),
    *,
    run_id: int | None = None,
    error: str | None = None,
) -> MemberRecord:
    """A member's record from its RunSummary and its ``latent/unique_latents`` points."""
    s = summary or RunSummary()
    per_remap = [r.final_return for r in s.remap_runs or []]
    if not per_remap and s.final_return is not None:
        per_remap = [s.final_return]
    curve = s.return_curve or []
    return MemberRecord(
        group=group.key,
        method=group.method,
        expert=group.expert.label,
        seed=seed,
        status=status,
        run_id=run_id,
        error=error,
        latents=s.latents,
        final_return=s.final_return,
        final_returns=per_remap,
        expert_return=s.expert_return,
        random_return=s.random_return,
        normalized_score=s.normalized_score,
        collapse=s.collapse,
        unique_latents=unique_latents_of(unique) if summary is not None or unique else None,
        return_curve=Curve(steps=[p.step for p in curve], values=[p.value for p in curve]),
    )


def _mean(values: Iterable[float | None]) -> float | None:
    xs = [v for v in values if v is not None]
    return float(np.mean(xs)) if xs else None


def aggregate_group(group: Group, members: Sequence[MemberRecord]) -> GroupAggregate:
    done = [m for m in members if m.status == "succeeded"]
    final = stat([m.final_return for m in done if m.final_return is not None])
    expert, random = _mean(m.expert_return for m in done), _mean(m.random_return for m in done)
    return GroupAggregate(
        group=group.key,
        method=group.method,
        expert=group.expert.label,
        expert_kind=group.expert.kind,
        noise=group.expert.noise,
        latents=sorted({m.latents for m in done if m.latents is not None}),
        seeds=len(members),
        finished=len(done),
        final_return=final,
        expert_return=expert,
        random_return=random,
        normalized_score=normalized_score(final.mean if final else None, expert, random),
        seeds_collapsed=sum(1 for m in done if m.collapse is not None and m.collapse.collapsed),
        # Live curves come from every member that has points, finished or not.
        return_curve=band(m.return_curve for m in members if m.return_curve.steps),
        unique_latents=band(m.unique_latents.curve for m in members if m.unique_latents),
    )


def sweep_status(statuses: Iterable[str]) -> SweepStatus:
    """running while any member runs (or some are done and others wait); queued while all
    wait; else succeeded, or why not: cancelled (also: members never run), crashed, failed."""
    s = list(statuses)
    if "running" in s or ("queued" in s and any(x != "queued" for x in s if x != "pending")):
        return "running"
    if s and all(x == "queued" for x in s):
        return "queued"
    if all(x == "succeeded" for x in s):
        return "succeeded"
    if any(x in ("cancelled", "stopped", "pending") for x in s):
        return "cancelled"
    if "crashed" in s:
        return "crashed"
    return "failed"


def aggregate(
    config: SweepConfig, members: Sequence[MemberRecord], status: SweepStatus | None = None
) -> SweepSummary:
    """The sweep's summary from its members' records (in any order)."""
    by_group: dict[str, list[MemberRecord]] = {}
    for m in members:
        by_group.setdefault(m.group, []).append(m)
    aggregates = []
    ordered: list[MemberRecord] = []
    for group in config.groups():
        mine = sorted(by_group.get(group.key, []), key=lambda m: m.seed)
        ordered.extend(mine)
        aggregates.append(aggregate_group(group, mine))
    return SweepSummary(
        status=status or sweep_status(m.status for m in ordered),
        config=config,
        members=ordered,
        groups=aggregates,
    )


# ----------------------------------------------------------------------------- on disk

SWEEP_FILE = "sweep.json"
ERROR_FILE = "error.txt"
UNIQUE_FILE = "unique_latents.json"
"""A finished member's ``latent/unique_latents`` series, kept beside its summary.json: with
the two, a member is finished without its (large) metrics.jsonl and weights, so a sweep's
results can be committed and resumed on another machine."""


def read_unique_latents(path: Path) -> list[tuple[int, float]]:
    """``latent/unique_latents`` points of a metrics.jsonl file (empty if there is none)."""
    out = []
    try:
        with open(path, encoding="utf-8") as fh:
            for line in fh:
                if '"latent/unique_latents"' not in line:
                    continue
                row = json.loads(line)
                value = row.get("latent/unique_latents")
                if value is not None:
                    out.append((int(row["step"]), float(value)))
    except OSError:
        return []
    return out


def read_member(
    group: Group, seed: int, root: Path, status: MemberStatus = "pending"
) -> MemberRecord:
    """A member's record from its directory: summary.json, metrics.jsonl, error.txt."""
    directory = group.member_dir(root, seed)
    error = None
    summary = summary_on_disk(directory)
    if summary is not None and summary.status in ("succeeded", "stopped", "failed"):
        status = summary.status
    elif (directory / ERROR_FILE).is_file():
        status, error = "failed", (directory / ERROR_FILE).read_text().strip()[:2000]
    unique: list[tuple[int, float]] = []
    if directory.is_dir():
        # A finished member's kept series first: what a clone of committed results reads too.
        kept = read_unique_file(directory) if status == "succeeded" else []
        unique = kept or read_unique_latents(directory / "metrics.jsonl")
    return member_record(group, seed, status, summary, unique, error=error)


def finished_only(summary: SweepSummary) -> SweepSummary:
    """The summary with the curves of finished members only: a report's view, which must not
    depend on the partial runs (and uncommitted files) of a sweep still going on."""
    members = [
        m
        if m.status == "succeeded"
        else m.model_copy(update={"unique_latents": None, "return_curve": Curve()})
        for m in summary.members
    ]
    return aggregate(summary.config, members, summary.status)


def read_unique_file(directory: Path) -> list[tuple[int, float]]:
    try:
        points = json.loads((directory / UNIQUE_FILE).read_text())
        return [(int(step), float(value)) for step, value in points]
    except (OSError, ValueError, TypeError):
        return []


def write_unique_file(directory: Path, every: int = 1) -> int:
    """Writes ``UNIQUE_FILE`` from the member's metrics.jsonl (every ``every``-th point: the
    steps stay aligned across members); the number of points written."""
    points = read_unique_latents(directory / "metrics.jsonl")[:: max(1, every)]
    write_atomic(directory / UNIQUE_FILE, json.dumps(points, separators=(",", ":")))
    return len(points)


def finished_on_disk(group: Group, seed: int, root: Path) -> bool:
    summary = summary_on_disk(group.member_dir(root, seed))
    return summary is not None and summary.status == "succeeded"


def read_sweep(root: Path) -> SweepSummary | None:
    try:
        return SweepSummary.model_validate_json((Path(root) / SWEEP_FILE).read_text())
    except (OSError, ValidationError, ValueError):
        return None


def finalize_sweep(config: SweepConfig, directory: Path, every: int = 8) -> SweepSummary:
    """Keeps what a finished member needs to be reported and resumed without its large files
    (``UNIQUE_FILE`` beside summary.json, every ``every``-th point), rewrites sweep.json."""
    for group in config.groups():
        for seed in group.seeds:
            member = group.member_dir(directory, seed)
            if (member / "metrics.jsonl").is_file():
                write_unique_file(member, every=every)
    summary = summarize_dir(config, directory)
    write_atomic(directory / SWEEP_FILE, summary.model_dump_json(indent=1) + "\n")
    return summary


def _run_group_task(
    config_json: str, seeds: list[int], out_dirs: list[str], data_root: str | None
) -> list[str | None]:
    """In a pool process: one group (or part of one); the error of each member, if any."""
    from ilpo.running.group import run_group

    config = RunConfig.model_validate_json(config_json)
    dirs = [Path(d) for d in out_dirs]
    try:
        run_group(config, seeds, dirs, data_root=Path(data_root) if data_root else None)
    except Exception as exc:  # recorded per member: the sweep goes on with the other groups
        message = f"{type(exc).__name__}: {exc}"
        log.exception("group %s seeds %s failed", config.method, seeds)
        errors: list[str | None] = []
        for d in dirs:
            if not (d / SUMMARY_FILE).is_file():
                d.mkdir(parents=True, exist_ok=True)
                (d / ERROR_FILE).write_text(message + "\n")
                errors.append(message)
            else:
                errors.append(None)
        return errors
    return [None] * len(seeds)


Task = tuple[Group, list[int]]


def plan(config: SweepConfig, root: Path, workers: int, resume: bool) -> list[Task]:
    """The (group, seeds) tasks still to run; a group is split only to keep every worker busy."""
    tasks: list[Task] = []
    for group in config.groups():
        todo = [s for s in group.seeds if not (resume and finished_on_disk(group, s, root))]
        if todo:
            tasks.append((group, todo))
    while len(tasks) < workers:
        largest = max(tasks, key=lambda t: len(t[1]), default=None)
        if largest is None or len(largest[1]) < 2:
            break
        tasks.remove(largest)
        half = len(largest[1]) // 2
        tasks += [(largest[0], largest[1][:half]), (largest[0], largest[1][half:])]
    return tasks


def summarize_dir(
    config: SweepConfig, root: Path, running: Iterable[tuple[str, int]] = ()
) -> SweepSummary:
    """The sweep's summary from what its directory holds now."""
    active = set(running)
    members = []
    for group in config.groups():
        for seed in group.seeds:
            status: MemberStatus = "running" if (group.key, seed) in active else "pending"
            members.append(read_member(group, seed, root, status))
    return aggregate(config, members)


def run_sweep(
    config: SweepConfig,
    out_dir: str | Path,
    workers: int = 2,
    resume: bool = True,
    data_root: Path | None = None,
    on_update: Callable[[SweepSummary], None] | None = None,
) -> SweepSummary:
    """Runs every member not finished yet; writes ``out_dir/sweep.json`` as groups finish.

    ``workers`` processes (1: in this process) each take whole groups. With ``resume``, members
    whose summary.json says succeeded are kept; the others start again from scratch.
    """
    root = Path(out_dir)
    root.mkdir(parents=True, exist_ok=True)
    with sweep_lock(root):
        return _run_sweep(config, root, workers, resume, data_root, on_update)


@contextmanager
def sweep_lock(root: Path) -> Iterator[None]:
    """Holds ``root``'s lock while the block runs; SweepError if another process holds it."""
    with (root / LOCK_FILE).open("a+") as handle:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            handle.seek(0)
            owner = handle.read().strip()
            raise SweepError(
                f"{root} is being run by another sweep process"
                f"{f' (pid {owner})' if owner else ''}: wait for it to finish or stop it first"
            ) from None
        handle.truncate(0)
        handle.write(f"{os.getpid()}\n")
        handle.flush()
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


def _run_sweep(
    config: SweepConfig,
    root: Path,
    workers: int,
    resume: bool,
    data_root: Path | None,
    on_update: Callable[[SweepSummary], None] | None,
) -> SweepSummary:
    previous = read_sweep(root)
    if previous is not None and resume and previous.config != config:
        raise SweepError(
            f"{root} holds a different sweep ({root / SWEEP_FILE}): use another --out, or "
            "--no-resume to start this one over"
        )
    tasks = plan(config, root, max(1, workers), resume)
    for group, seeds in tasks:  # partial outputs of unfinished members are not resumable
        for seed in seeds:
            shutil.rmtree(group.member_dir(root, seed), ignore_errors=True)
    running: set[tuple[str, int]] = {(g.key, s) for g, seeds in tasks for s in seeds}

    def publish() -> SweepSummary:
        summary = summarize_dir(config, root, running)
        write_atomic(root / SWEEP_FILE, summary.model_dump_json(indent=1) + "\n")
        if on_update is not None:
            on_update(summary)
        return summary

    last = publish()
    args = [
        (
            group.config.model_dump_json(),
            seeds,
            [str(group.member_dir(root, s)) for s in seeds],
            str(data_root) if data_root else None,
        )
        for group, seeds in tasks
    ]
    if workers <= 1 or len(tasks) <= 1:
        for (group, seeds), arg in zip(tasks, args, strict=True):
            _run_group_task(*arg)
            running.difference_update((group.key, s) for s in seeds)
            last = publish()
        return last
    import multiprocessing as mp

    with ProcessPoolExecutor(
        max_workers=min(workers, len(tasks)), mp_context=mp.get_context("spawn")
    ) as pool:
        pending: dict[Future[list[str | None]], Task] = {
            pool.submit(_run_group_task, *arg): task for task, arg in zip(tasks, args, strict=True)
        }
        try:
            while pending:
                done, _ = wait(pending, return_when=FIRST_COMPLETED)
                for future in done:
                    group, seeds = pending.pop(future)
                    future.result()
                    running.difference_update((group.key, s) for s in seeds)
                last = publish()
        except BaseException:
            for future in pending:
                future.cancel()
            running.clear()
            publish()
            raise
    return last


def format_sweep(summary: SweepSummary) -> str:
    """One line per group for a terminal."""
    lines = [f"sweep {summary.config.env}: {summary.status}"]
    for g in summary.groups:
        f = g.final_return
        text = "no finished seed" if f is None else f"return {f.mean:.1f}"
        if f is not None and f.std is not None and f.ci95 is not None:
            text += f" +- {f.std:.1f} (95% CI {f.ci95[0]:.1f} .. {f.ci95[1]:.1f})"
        score = "" if g.normalized_score is None else f", normalized {g.normalized_score:.2f}"
        lines.append(
            f"{g.group:<28} {g.finished}/{g.seeds} seeds  {text}{score}, "
            f"{g.seeds_collapsed} of {g.finished} collapsed"
        )
    return "\n".join(lines)

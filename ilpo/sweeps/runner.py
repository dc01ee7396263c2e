"""Running a sweep: its directory on disk, the plan of what is left, the lock, ``run_sweep``.

This module owns the files of a sweep directory (every member writes into
``DIR/<group>/seed-<s>/``; ``DIR/sweep.json`` is rewritten, atomically, as groups finish), the
plan of the (group, seeds) tasks still to run, the directory's lock and ``run_sweep``, which
is ``ilpo sweep``: a pool of worker processes, each taking whole groups. Resuming skips the
members whose ``summary.json`` says succeeded. One sweep process at a time holds a directory
(``LOCK_FILE``): a second one would delete, as unfinished, the members the first is training.

The config and its groups are ``ilpo.sweeps.config``, the records and aggregates
``ilpo.sweeps.aggregation``; their names are re-exported here, where they were before the split.
"""

from __future__ import annotations

import fcntl
import json
import logging
import os
import shutil
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from contextlib import contextmanager
from pathlib import Path

from pydantic import ValidationError

from ilpo.atomic import write_atomic
from ilpo.config import Latents, RunConfig  # noqa: F401  (re-exported)
from ilpo.summary import (
    SUMMARY_FILE,
    summary_on_disk,
)
from ilpo.sweeps.aggregation import (  # noqa: F401  (re-exported: the names before the split)
    CURVE_POINTS,
    SWEEP_VERSION,
    Band,
    Curve,
    GroupAggregate,
    MemberRecord,
    MemberStatus,
    Stat,
    SweepStatus,
    SweepSummary,
    UniqueLatents,
    _mean,
    aggregate,
    aggregate_group,
    band,
    downsample,
    finished_only,
    format_sweep,
    member_record,
    stat,
    sweep_status,
    t_quantile,
    unique_latents_of,
)
from ilpo.sweeps.config import (  # noqa: F401
    DEFAULT_LATENTS,
    DEFAULT_NOISE,
    OWNED_FIELDS,
    ExpertSpec,
    Group,
    SweepConfig,
    groups,
)

log = logging.getLogger(__name__)

LOCK_FILE = ".sweep.lock"
"""Held (``flock``) by the process running a sweep directory; the kernel drops it on exit."""


class SweepError(ValueError):
    """A sweep that cannot run as asked (one line for the CLI, 422 for the service)."""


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

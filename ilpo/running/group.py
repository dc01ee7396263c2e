"""The pipeline of S seeds of one (env, method, expert, |Z|) group, trained together.

``run_group`` does what ``run_pipeline`` does for each seed, sharing what does not depend on
the seed: the dataset and its Ward clustering run once (the paper uses the same data for
every training seed: ``dataset_seed`` is shared), pre-training and latent learning run as one
``LatentEnsemble`` (``ilpo.training.ensemble``: member i trains as the single run with seed i
would),
then every member is remapped and evaluated. Pixel environments (``ilpo/PongPixels-v0``) have
no ensemble: their members run one by one through ``run_pipeline``. Each member's ``out_dir``
gets what ``run_pipeline`` writes: metrics.jsonl, summary.json (``config.seed`` = that seed),
latent_model.pt and arn.pt.

A member's ``timings`` are the group's: the wall time of each phase for all S seeds together
(``ensemble_size`` in the summary says how many).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

import torch

from ilpo import native
from ilpo.config import RunConfig
from ilpo.environments.observation import ObservationMap
from ilpo.environments.registry import env_info
from ilpo.networks.vector import ActionRemapper, LatentModel
from ilpo.remapping.batched import final_evaluation_batched, remap_batched
from ilpo.remapping.evaluate import random_return
from ilpo.remapping.single import RemapResult
from ilpo.running.pipeline import (
    PhaseTimer,
    cached_references,
    expert_reference,
    prepare_data,
    repeat_fields,
    repeat_seeds,
    run_pipeline,
    score_fields,
    start_summary,
    write_summary,
)
from ilpo.summary import RunSummary
from ilpo.training.callbacks import Callback, CallbackList, TrainingStopped, stop_message
from ilpo.training.ensemble import (
    LatentEnsemble,
    learn_latent_policy_ensemble,
    pretrain_ensemble,
    resolve_device,
)
from ilpo.training.sinks import JsonlSink, MetricsSink, MultiSink


@dataclass(frozen=True)
class MemberRemap:
    """One member's remapping runs (``config.remap.repeats`` of them), or why it stopped."""

    results: list[RemapResult]
    seeds: list[int]
    stopped: str | None = None


class _StopLatch(Callback):
    """One member's callback inside a batch that cannot drop a member halfway: a member's
    stop is remembered (its results are discarded after the batch); the batch itself stops
    only when every member has asked to."""

    def __init__(self, inner: Callback, latches: list[_StopLatch]) -> None:
        self.inner, self.latches = inner, latches
        self.stopped: str | None = None
        latches.append(self)

    def on_phase_start(self, phase: str, total: int) -> None:
        self.inner.on_phase_start(phase, total)

    def on_step(self, phase: str, step: int, total: int) -> bool:
        if self.stopped is None and not self.inner.on_step(phase, step, total):
            self.stopped = stop_message(phase, step)
        return any(latch.stopped is None for latch in self.latches)

    def on_phase_end(self, phase: str) -> None:
        self.inner.on_phase_end(phase)

    def on_event(self, kind: str, message: str) -> None:
        self.inner.on_event(kind, message)


def _remap_members(
    models: Sequence[LatentModel],
    configs: Sequence[RunConfig],
    sinks: Sequence[MetricsSink],
    callbacks: Sequence[Callback],
    device: torch.device,
    observation: ObservationMap | None = None,
) -> list[MemberRemap]:
    """The remapping stage of every member: all ``remap.repeats`` runs of all members at once
    (``ilpo.remapping.batched``: run for run what ``remap_actions`` does with the same seed)."""
    if not models:
        return []
    config = configs[0]
    seeds = [repeat_seeds(c) for c in configs]
    latches: list[_StopLatch] = []
    wrapped = [_StopLatch(cb, latches) for cb in callbacks]
    try:
        results = remap_batched(
            list(models), config.env, config.remap, seeds, sinks=list(sinks),
            callbacks=list(wrapped), log_every=config.log_every, device=device,
            observation=observation,
        )  # fmt: skip
    except TrainingStopped as stop:  # every member asked to stop
        return [MemberRemap([], [], latch.stopped or str(stop)) for latch in latches]
    return [
        MemberRemap([], [], latch.stopped) if latch.stopped else MemberRemap(runs, member_seeds)
        for runs, member_seeds, latch in zip(results, seeds, latches, strict=True)
    ]


def _evaluate_members(
    models: Sequence[LatentModel],
    configs: Sequence[RunConfig],
    remaps: Sequence[MemberRemap],
    sinks: Sequence[MetricsSink],
    callbacks: Sequence[Callback],
    device: torch.device,
    observation: ObservationMap | None = None,
) -> list[dict[str, Any] | str]:
    """The final greedy episodes of every remapped member, all at once: its ``RunSummary``
    fields, or why it stopped."""
    if not models:
        return []
    config = configs[0]
    latches: list[_StopLatch] = []
    wrapped = [_StopLatch(cb, latches) for cb in callbacks]
    try:
        # vector models (see above), so their remappers are ActionRemappers
        arns = [[cast(ActionRemapper, r.arn) for r in remap.results] for remap in remaps]
        returns = final_evaluation_batched(
            list(models), arns, config.env,
            config.remap.final_episodes, seeds=[remap.seeds for remap in remaps],
            callbacks=list(wrapped), device=device, observation=observation,
        )  # fmt: skip
    except TrainingStopped as stop:
        return [latch.stopped or str(stop) for latch in latches]
    out: list[dict[str, Any] | str] = []
    for c, remap, member_returns, sink, latch in zip(
        configs, remaps, returns, sinks, latches, strict=True
    ):
        if latch.stopped:
            out.append(latch.stopped)
        else:
            out.append(repeat_fields(c, remap.results, remap.seeds, member_returns, sink))
    return out


def member_configs(config: RunConfig, seeds: Sequence[int]) -> list[RunConfig]:
    """``config`` with each training seed (validated: distinct seeds in range)."""
    if len(set(seeds)) != len(seeds):
        raise ValueError(f"seeds of a group must be distinct, got {list(seeds)}")
    return [RunConfig.model_validate({**config.model_dump(), "seed": s}) for s in seeds]


def run_group(
    config: RunConfig,
    seeds: Sequence[int],
    out_dirs: Sequence[Path],
    *,
    sinks: Sequence[MetricsSink | None] | None = None,
    callbacks: Sequence[Callback | None] | None = None,
    data_root: Path | None = None,
    device: str | torch.device = "cpu",
) -> list[RunSummary]:
    """Runs ``config`` for every seed in ``seeds`` (``config.seed`` is ignored), member i
    writing to ``out_dirs[i]`` and reporting to ``sinks[i]`` / ``callbacks[i]``.

    ``device`` ("cpu" or "cuda") is where pre-training and latent learning run; remapping
    and evaluation act in CPU environments. A callback returning False stops its member
    only (its summary says ``stopped``). Returns the members' summaries in seed order.
    """
    if not seeds:
        raise ValueError("a group needs at least one seed")
    n = len(seeds)
    sinks = list(sinks) if sinks is not None else [None] * n
    callbacks = list(callbacks) if callbacks is not None else [None] * n
    if not len(out_dirs) == len(sinks) == len(callbacks) == n:
        raise ValueError("seeds, out_dirs, sinks and callbacks must have one entry per member")
    if len({Path(d).resolve() for d in out_dirs}) != n:
        raise ValueError("each member needs its own output directory")
    dev = resolve_device(device)
    configs = member_configs(config, seeds)
    if env_info(config.env).pixels:
        # LatentEnsemble stacks vector models only: the members of a pixel group train one
        # by one, each exactly as its single run (the rendered dataset is cached after the
        # first). Their summaries have no ensemble_size: each ran alone.
        if dev.type != "cpu":
            raise ValueError(
                f"{config.env}: pixel groups train member by member with run_pipeline, "
                "which runs on the CPU; use device='cpu'"
            )
        return [
            run_pipeline(c, out, sink=sink, callback=cb, data_root=data_root)
            for c, out, sink, cb in zip(configs, out_dirs, sinks, callbacks, strict=True)
        ]
    outs = [Path(d) for d in out_dirs]
    for out in outs:
        out.mkdir(parents=True, exist_ok=True)
    cbs = [cb or Callback() for cb in callbacks]
    metrics = [
        MultiSink([JsonlSink(out / "metrics.jsonl"), *([sink] if sink is not None else [])])
        for out, sink in zip(outs, sinks, strict=True)
    ]
    torch.set_num_threads(config.threads)
    timer = PhaseTimer()
    path = native.report(dev)  # after set_num_threads: one thread or torch's products
    summaries = [{**start_summary(c), "ensemble_size": n, "native": path} for c in configs]
    started = time.perf_counter()
    try:
        _run_group(configs, outs, metrics, cbs, summaries, timer, data_root, dev)
    finally:
        timer.timings["total"] = round(time.perf_counter() - started, 3)
        for sink in metrics:
            sink.close()
        results = []
        for summary, out in zip(summaries, outs, strict=True):
            summary["timings"] = dict(timer.timings)
            results.append(write_summary(summary, out))
    return results


def _run_group(
    configs: list[RunConfig],
    outs: list[Path],
    metrics: list[MultiSink],
    cbs: list[Callback],
    summaries: list[dict[str, Any]],
    timer: PhaseTimer,
    data_root: Path | None,
    device: torch.device,
) -> None:
    """The phases; each member's summary dict collects its fields as they come."""
    config, seeds = configs[0], [c.seed for c in configs]
    run_data = prepare_data(config, data_root, CallbackList(cbs), timer)  # once for all seeds
    for summary in summaries:
        summary.update(run_data.summary_fields())
    data, labels = run_data.transitions, run_data.labels
    ensemble = LatentEnsemble.from_seeds(
        seeds, run_data.obs_dim, run_data.n_latents, device=device, **config.network.model_dump()
    )

    def stop(i: int, reason: str) -> None:
        summaries[i].update(status="stopped", stopped=reason)

    if labels is not None:
        with timer.phase("pretrain"):
            outcomes = pretrain_ensemble(
                ensemble, data, labels, config.pretrain, seeds=seeds, sinks=metrics,
                callbacks=cbs, log_every=config.log_every,
            )  # fmt: skip
        for i, outcome in enumerate(outcomes):
            if outcome.stopped is not None:
                stop(i, outcome.stopped)  # as a single run, without the unfinished phase
            else:
                summaries[i]["pretrain"] = outcome.last

    with timer.phase("latent"):
        outcomes = learn_latent_policy_ensemble(
            ensemble, data, config.latent, config.collapse, seeds=seeds, sinks=metrics,
            callbacks=cbs, log_every=config.log_every,
            guidance_labels=labels if config.method == "guided" else None,
            probe=run_data.probe,
        )  # fmt: skip
    live = []
    for i, outcome in enumerate(outcomes):
        if summaries[i]["status"] == "stopped":
            continue  # stopped in pre-training
        if outcome.stopped is not None:
            stop(i, outcome.stopped)
            if outcome.detector is not None and outcome.detector.alarm:  # on_collapse = stop
                summaries[i]["collapse"] = outcome.detector.verdict()
            continue
        assert outcome.detector is not None
        summaries[i]["latent"] = outcome.last
        summaries[i]["collapse"] = outcome.detector.verdict()
        live.append(i)
    models = {i: ensemble.member(i) for i in live}
    for i in live:
        torch.save(models[i].state_dict(), outs[i] / "latent_model.pt")

    def pick(items: Sequence[Any], among: list[int]) -> list[Any]:
        return [items[i] for i in among]

    with timer.phase("remap"):
        remaps = _remap_members(
            [models[i] for i in live], pick(configs, live), pick(metrics, live),
            pick(cbs, live), device, run_data.observation,
        )  # fmt: skip
    remapped = []
    for i, remap in zip(live, remaps, strict=True):
        if remap.stopped is not None:
            stop(i, remap.stopped)
        else:
            torch.save(remap.results[0].arn.state_dict(), outs[i] / "arn.pt")
            remapped.append((i, remap))

    with timer.phase("eval"):
        done = [i for i, _ in remapped]
        evaluated = _evaluate_members(
            [models[i] for i in done], pick(configs, done), [r for _, r in remapped],
            pick(metrics, done), pick(cbs, done), device, run_data.observation,
        )  # fmt: skip
        episodes = config.remap.final_episodes
        random = 0.0  # the same for all seeds
        if done and config.reference_episodes is not None:  # cached references instead
            cached = cached_references(config, data_root, expert=False)[1]
            assert cached is not None
            random = cached
        elif done:
            random = random_return(config.env, episodes)
        experts: dict[int | None, float | None] = {}
        for i, fields in zip(done, evaluated, strict=True):
            if isinstance(fields, str):
                stop(i, fields)
                continue
            # The deterministic expert's return does not depend on the seed: computed once.
            key = None if configs[i].expert == "deterministic" else i
            if key not in experts and configs[i].reference_episodes is not None:
                experts[key] = cached_references(configs[i], data_root, random=False)[0]
            elif key not in experts:
                experts[key] = expert_reference(configs[i], episodes)
            summaries[i].update(fields)
            summaries[i].update(score_fields(fields["final_return"], experts[key], random))
            summaries[i]["status"] = "succeeded"

"""The whole pipeline of one run: data, (mode prior, pre-training), latent learning, remapping,
evaluation. ``ilpo run`` and the service's workers both call ``run_pipeline``.

Output directory:
- ``metrics.jsonl``: every metric point (see ``ilpo.sinks``)
- ``latent_model.pt``, ``arn.pt``: trained weights (state dicts; load with weights_only=True)
- ``summary.json``: final return, return curve, reference returns, collapse verdict, timings
"""

from __future__ import annotations

import logging
import math
import random
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ilpo.callbacks import Callback, CallbackList, TrainingStopped
from ilpo.config import RunConfig
from ilpo.data import Dataset, get_dataset, load_dataset
from ilpo.envs import env_info
from ilpo.evaluate import random_return, run_episodes
from ilpo.models import LatentModel
from ilpo.priors import Dendrogram
from ilpo.remap import RemapResult, final_evaluation, remap_actions
from ilpo.sinks import JsonlSink, MetricsSink, MultiSink, NullSink
from ilpo.summary import (
    CurvePoint,
    DatasetSummary,
    RemapRun,
    RunSummary,
    normalized_score,
)
from ilpo.train import learn_latent_policy, pretrain

log = logging.getLogger(__name__)

REPEAT_SEED_STRIDE = 100_003  # remapping run r of seed s uses seed s + r * stride


class RepeatedPhase(Callback):
    """Shows the caller R repeats of one phase as a single phase of R times the steps."""

    def __init__(self, inner: Callback, index: int, repeats: int) -> None:
        self.inner, self.index, self.repeats = inner, index, repeats

    def on_phase_start(self, phase: str, total: int) -> None:
        if self.index == 0:
            self.inner.on_phase_start(phase, total * self.repeats)
        elif phase == "remap":
            self.inner.on_event("info", f"remapping run {self.index + 1} of {self.repeats}")

    def on_step(self, phase: str, step: int, total: int) -> bool:
        return self.inner.on_step(phase, self.index * total + step, total * self.repeats)

    def on_phase_end(self, phase: str) -> None:
        if self.index == self.repeats - 1:
            self.inner.on_phase_end(phase)

    def on_event(self, kind: str, message: str) -> None:
        self.inner.on_event(kind, message)


def mean_curve(curves: list[list[tuple[int, float]]]) -> list[tuple[int, float]]:
    """Step-wise mean of return curves evaluated at the same steps."""
    out = []
    for points in zip(*curves, strict=True):
        steps, values = zip(*points, strict=True)
        out.append((steps[0], float(np.mean(values))))
    return out


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


class _Timer:
    def __init__(self) -> None:
        self.timings: dict[str, float] = {}

    @contextmanager
    def phase(self, name: str):
        start = time.perf_counter()
        try:
            yield
        finally:
            self.timings[name] = round(self.timings.get(name, 0.0) + time.perf_counter() - start, 3)


def load_run_dataset(
    config: RunConfig, data_root: Path | None, callback: Callback
) -> tuple[Dataset, str]:
    """The user's file, or the cached recording from the shipped expert (recorded on first use)."""
    if config.dataset is not None:
        dataset = load_dataset(config.dataset, env_id=config.env)
        return dataset, str(config.dataset)
    dataset, path, recorded = get_dataset(config.dataset_config(), root=data_root)
    if recorded:
        callback.on_event("info", f"recorded {len(dataset)} transitions to {path}")
    return dataset, str(path)


def resolve_latents(
    config: RunConfig, deltas: np.ndarray, n_actions: int, dendrogram: Dendrogram | None
) -> tuple[int, str]:
    """|Z| and where it came from: 'given', 'actions' (ILPO's default) or 'auto' (Sec. 6.3)."""
    if isinstance(config.latents, int):
        return config.latents, "given"
    if config.latents == "auto":
        from ilpo.diagnostics.selection import sweep_disparities

        # Transitions only: the selection never sees the ground-truth actions.
        return sweep_disparities(deltas, dendrogram=dendrogram).chosen_k, "auto"
    return max(2, n_actions), "actions"


def expert_reference(config: RunConfig, episodes: int) -> float | None:
    """Return of the demonstrator that recorded the data (same kind and noise), if shipped."""
    from ilpo.experts.policy import load_expert

    try:
        expert = load_expert(config.env)
    except (ValueError, FileNotFoundError):
        return None
    rng = np.random.default_rng(config.seed + 31_337)
    act = expert.actor(config.expert, config.noise, rng, env_info(config.env).n_actions)
    return float(np.mean(run_episodes(config.env, act, episodes, seed=30_000)))


def remap_repeats(
    model: LatentModel, config: RunConfig, metrics: MetricsSink, callback: Callback
) -> tuple[list[RemapResult], list[int]]:
    """``config.remap.repeats`` independent remappings of the frozen latent policy.

    Only the first streams its metrics; the others are summarised after the evaluation.
    """
    repeats = config.remap.repeats
    seeds = [config.seed + REPEAT_SEED_STRIDE * r for r in range(repeats)]
    results = []
    for r, seed in enumerate(seeds):
        sink = metrics if r == 0 else NullSink()
        phase = RepeatedPhase(callback, r, repeats)
        result = remap_actions(
            model, config.env, config.remap, seed=seed, sink=sink, callback=phase,
            log_every=config.log_every,
        )  # fmt: skip
        results.append(result)
    return results, seeds


def evaluate_repeats(
    model: LatentModel,
    config: RunConfig,
    results: list[RemapResult],
    seeds: list[int],
    metrics: MetricsSink,
    callback: Callback,
) -> dict[str, Any]:
    """``RunSummary`` fields from greedy episodes after each remapping.

    The final return is the mean over all of them.
    """
    runs, episodes = [], []
    for r, (result, seed) in enumerate(zip(results, seeds, strict=True)):
        returns = final_evaluation(
            model, result.arn, config.env, config.remap.final_episodes, seed=seed,
            callback=RepeatedPhase(callback, r, len(results)),
        )  # fmt: skip
        episodes.extend(returns)
        runs.append(
            RemapRun(
                seed=seed,
                final_return=float(np.mean(returns)),
                return_curve=curve_points(result.return_curve),
            )
        )
    curve = mean_curve([result.return_curve for result in results])
    if len(results) > 1:
        for step, value in curve:
            metrics.write(step, {"eval/mean_return": value})
    final_return = float(np.mean(episodes))
    metrics.write(config.remap.steps, {"eval/final_return": final_return})
    return {
        "final_return": final_return,
        "final_returns": episodes,
        "return_curve": curve_points(curve),
        "remap_runs": runs,
        "zstar_counts": results[0].zstar_counts,
    }


def curve_points(curve: list[tuple[int, float]]) -> list[CurvePoint]:
    return [CurvePoint(step=step, value=value) for step, value in curve]


def run_pipeline(
    config: RunConfig,
    out_dir: str | Path,
    sink: MetricsSink | None = None,
    callback: Callback | None = None,
    data_root: Path | None = None,
) -> RunSummary:
    """Runs ``config`` end to end and returns the summary (also written to summary.json)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    callback = callback or Callback()
    sinks: list[MetricsSink] = [JsonlSink(out / "metrics.jsonl")]
    if sink is not None:
        sinks.append(sink)
    metrics = MultiSink(sinks)
    torch.set_num_threads(config.threads)
    seed_everything(config.seed)
    timer = _Timer()
    info = env_info(config.env)
    # The RunSummary's fields as the phases produce them; validated once at the end.
    summary: dict[str, Any] = {
        "status": "running",
        "config": config.model_dump(mode="json"),
        "env": config.env,
        "method": config.method,
        "expert": config.expert,
        "seed": config.seed,
        "n_actions": info.n_actions,
    }
    started = time.perf_counter()
    try:
        with timer.phase("dataset"):
            callback.on_phase_start("dataset", 0)
            dataset, dataset_path = load_run_dataset(config, data_root, callback)
            callback.on_phase_end("dataset")
        data = dataset.transitions
        summary["dataset"] = DatasetSummary(
            path=dataset_path,
            size=len(dataset),
            episodes=dataset.metadata.n_episodes,
            expert=dataset.metadata.expert,
            noise=dataset.metadata.noise,
            episode_return_mean=dataset.metadata.episode_return_mean,
        )
        deltas = data.deltas
        dendrogram = None
        if config.uses_mode_prior or config.latents == "auto":
            with timer.phase("clustering"):
                callback.on_phase_start("clustering", 0)
                # Algorithm 1, line 2: one Ward dendrogram of the transitions serves the
                # cluster-count selection and the pseudo-labels.
                dendrogram = Dendrogram(deltas)
                n_latents, source = resolve_latents(config, deltas, info.n_actions, dendrogram)
                callback.on_phase_end("clustering")
        else:
            n_latents, source = resolve_latents(config, deltas, info.n_actions, None)
        summary["latents"], summary["latents_source"] = n_latents, source
        obs_dim = int(math.prod(data.obs_shape))
        model = LatentModel(obs_dim, n_latents)

        labels = None
        if config.uses_mode_prior:
            assert dendrogram is not None
            labels = dendrogram.cut(n_latents)
            summary["cluster_sizes"] = np.bincount(labels, minlength=n_latents).tolist()
            with timer.phase("pretrain"):
                summary["pretrain"] = pretrain(
                    model, data, labels, config.pretrain, seed=config.seed, sink=metrics,
                    callback=callback, log_every=config.log_every,
                )  # fmt: skip

        with timer.phase("latent"):
            latent_last, detector = learn_latent_policy(
                model, data, config.latent, config.collapse, seed=config.seed, sink=metrics,
                callback=callback, log_every=config.log_every,
                guidance_labels=labels if config.method == "guided" else None,
            )  # fmt: skip
        summary["latent"] = latent_last
        summary["collapse"] = detector.verdict()
        torch.save(model.state_dict(), out / "latent_model.pt")

        with timer.phase("remap"):
            results, seeds = remap_repeats(model, config, metrics, callback)
        torch.save(results[0].arn.state_dict(), out / "arn.pt")

        with timer.phase("eval"):
            summary.update(evaluate_repeats(model, config, results, seeds, metrics, callback))
            summary["expert_return"] = expert_reference(config, config.remap.final_episodes)
            summary["random_return"] = random_return(config.env, config.remap.final_episodes)
        summary["normalized_score"] = normalized_score(
            summary["final_return"], summary["expert_return"], summary["random_return"]
        )
        summary["status"] = "succeeded"
    except TrainingStopped as stop:
        summary["status"] = "stopped"
        summary["stopped"] = str(stop)
    finally:
        timer.timings["total"] = round(time.perf_counter() - started, 3)
        summary["timings"] = timer.timings
        metrics.close()
        result = RunSummary(**summary)
        if result.status != "running":
            (out / "summary.json").write_text(result.model_dump_json(indent=2) + "\n")
    return result


def format_summary(summary: RunSummary) -> str:
    """A few lines for a terminal."""
    lines = [f"status: {summary.status}"]
    if summary.final_return is not None:
        score = summary.normalized_score
        lines.append(
            f"final return {summary.final_return:.1f}"
            + ("" if score is None else f" (normalized score {score:.2f})")
            + f", expert {summary.expert_return}, random {summary.random_return},"
            f" |Z| = {summary.latents}"
        )
    if summary.collapse is not None:
        lines.append(summary.collapse.verdict)
    timings = summary.timings or {}
    lines.append("timings: " + ", ".join(f"{k} {v:.1f}s" for k, v in timings.items()))
    return "\n".join(lines)


__all__ = ["CallbackList", "format_summary", "run_pipeline"]

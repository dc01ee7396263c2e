"""The whole pipeline of one run: data, (mode prior, pre-training), latent learning, remapping,
evaluation. ``ilpo run`` and the service's workers both call ``run_pipeline``;
``ilpo.running.group.run_group`` runs the same phases, built from the same pieces (``prepare_data``,
``remap_repeats``, ``evaluate_repeats``, ``start_summary``, ``write_summary``), for several
seeds at once.

Output directory:
- ``metrics.jsonl``: every metric point (see ``ilpo.training.sinks``)
- ``latent_model.pt``, ``arn.pt``: trained weights (state dicts; load with weights_only=True)
- ``summary.json``: final return, return curve, reference returns, collapse verdict, timings
"""

from __future__ import annotations

import logging
import math
import random
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ilpo.config import NetworkConfig, RunConfig
from ilpo.data.datasets import Dataset, Transitions, get_dataset, load_dataset, observe_transitions
from ilpo.data.frames import write_frame_previews
from ilpo.data.pixels import is_pixel_data, prior_points
from ilpo.diagnostics.probe import ActionProbe, action_probe
from ilpo.environments.observation import ObservationMap
from ilpo.environments.registry import env_info, expert_key, vector_twin
from ilpo.experts.normalization import observation_map
from ilpo.networks.pixel import PixelLatentModel, check_model_fits, make_latent_model
from ilpo.networks.vector import LatentModel, seeded_latent_model
from ilpo.paper.tables import paper_latents
from ilpo.priors import Dendrogram, prior_features
from ilpo.remapping.evaluate import random_return, run_episodes
from ilpo.remapping.single import RemapResult, final_evaluation, remap_actions
from ilpo.summary import (
    CurvePoint,
    DatasetSummary,
    NativeReport,
    RemapRun,
    RunSummary,
    normalized_score,
    write_summary_file,
)
from ilpo.training.callbacks import Callback, CallbackList, TrainingStopped
from ilpo.training.single import CollapseStop, learn_latent_policy, pretrain
from ilpo.training.sinks import JsonlSink, MetricsSink, MultiSink, NullSink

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


class PhaseTimer:
    """Wall time per phase, in seconds (``summary.json``'s ``timings``)."""

    def __init__(self) -> None:
        self.timings: dict[str, float] = {}

    @contextmanager
    def phase(self, name: str) -> Iterator[None]:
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
    info = env_info(config.env)
    if info.pixels:
        # The paper's Pong from pixels: the vector expert's recording, drawn as frames.
        from ilpo.data.pixels import get_pixel_dataset

        recording = config.dataset_config()  # of the vector twin
        dataset, path, rendered = get_pixel_dataset(recording, info.obs_shape[2], root=data_root)
        if rendered:
            callback.on_event("info", f"rendered {len(dataset)} pixel transitions to {path}")
        return dataset, str(path)
    dataset, path, recorded = get_dataset(config.dataset_config(), root=data_root)
    if recorded:
        callback.on_event("info", f"recorded {len(dataset)} transitions to {path}")
    return dataset, str(path)


@dataclass(frozen=True)
class RunData:
    """What the training phases of a run read: transitions, |Z| and the cluster labels."""

    transitions: Transitions
    dataset: DatasetSummary
    n_latents: int
    latents_source: str
    labels: np.ndarray | None
    """Cluster pseudo-labels z^1 (Algorithm 1, line 2) for the methods with the mode prior."""
    probe: ActionProbe | None = None
    """The ground-truth probe (diagnostics only, never fed to training), when actions exist."""
    observation: ObservationMap | None = None
    """The run's observation map (``RunConfig.observation``): ``transitions`` are already in its
    space, and remapping and evaluation apply it to every observation (None: raw)."""

    @property
    def obs_dim(self) -> int:
        return int(math.prod(self.transitions.obs_shape))

    @property
    def pixels(self) -> bool:
        return is_pixel_data(self.transitions)

    def initial_model(
        self, seed: int, env_id: str, network: NetworkConfig | None = None
    ) -> LatentModel | PixelLatentModel:
        """The untrained latent model of training seed ``seed`` for this data (a vector one of
        the shape ``network``), checked against the environment it will act in (clear
        messages when they do not fit)."""
        if self.pixels:
            torch.manual_seed(seed)  # as seeded_latent_model: the seed alone sets the init
            model: LatentModel | PixelLatentModel = make_latent_model(
                self.transitions.obs_shape, self.n_latents
            )
        else:
            shape = (network or NetworkConfig()).model_dump()  # LatentModel's own argument names
            model = seeded_latent_model(seed, self.obs_dim, self.n_latents, **shape)
        check_model_fits(model, env_info(env_id).obs_shape, env_id)
        return model

    def summary_fields(self) -> dict[str, Any]:
        fields: dict[str, Any] = {
            "dataset": self.dataset,
            "latents": self.n_latents,
            "latents_source": self.latents_source,
        }
        if self.labels is not None:
            fields["cluster_sizes"] = np.bincount(self.labels, minlength=self.n_latents).tolist()
        return fields


def prepare_data(
    config: RunConfig, data_root: Path | None, callback: Callback, timer: PhaseTimer
) -> RunData:
    """The dataset and clustering phases: the data, |Z| and (mode prior) the cluster labels.

    They depend on the data settings only, never on the training seed: a group of seeds
    (``ilpo.running.group``) runs them once.
    """
    with timer.phase("dataset"):
        callback.on_phase_start("dataset", 0)
        dataset, dataset_path = load_run_dataset(config, data_root, callback)
        callback.on_phase_end("dataset")
    # One observation map for everything the models see (ilpo.environments.observation).
    obs_map = observation_map(config.observation, config.env, dataset.transitions.states)
    data = observe_transitions(dataset.transitions, obs_map)
    summary = DatasetSummary(
        path=dataset_path,
        size=len(dataset),
        episodes=dataset.metadata.n_episodes,
        expert=dataset.metadata.expert,
        noise=dataset.metadata.noise,
        episode_return_mean=dataset.metadata.episode_return_mean,
    )
    n_actions = env_info(config.env).n_actions
    dendrogram = None
    if config.uses_mode_prior or config.latents == "auto":
        with timer.phase("clustering"):
            callback.on_phase_start("clustering", 0)
            # Algorithm 1, line 2: one Ward dendrogram of the transitions serves the
            # cluster-count selection and the pseudo-labels. Images are clustered after the
            # fixed pooled-PCA reduction of ilpo.data.pixels (vectors: the raw deltas).
            points = prior_features(prior_points(data), config.prior_features, data.states)
            dendrogram = Dendrogram(points)
            n_latents, source = resolve_latents(config, points, n_actions, dendrogram, callback)
            callback.on_phase_end("clustering")
    else:
        n_latents, source = resolve_latents(config, None, n_actions, None)
    labels = None
    if config.uses_mode_prior:
        assert dendrogram is not None
        labels = dendrogram.cut(n_latents)
    # Diagnostics only: the probe keeps its slice of the expert's actions to itself.
    # (its states in the run's observation space, as the model sees them).
    probe = action_probe(replace(dataset, transitions=data), config.collapse.probe_size)
    return RunData(data, summary, n_latents, source, labels, probe, obs_map)


def resolve_latents(
    config: RunConfig,
    deltas: np.ndarray | None,
    n_actions: int,
    dendrogram: Dendrogram | None,
    callback: Callback | None = None,
) -> tuple[int, str]:
    """|Z| and where it came from: 'given', 'actions' (ILPO's default), 'paper' (Table 2) or
    'auto' (Sec. 6.3).

    ``deltas``: the prior's points (``prior_points``), needed for 'auto' only."""
    if isinstance(config.latents, int):
        return config.latents, "given"
    if config.latents == "paper":
        k = paper_latents(config.env, config.expert)
        assert k is not None  # RunConfig validated it
        return k, "paper"
    if config.latents == "auto":
        from ilpo.diagnostics.selection import choose_latents

        assert deltas is not None

        # Transitions only: the selection never sees the ground-truth actions. The criterion
        # is AnalysisConfig's default (kcriteria.DEFAULT_CRITERION), as in `ilpo analyze`.
        choice = choose_latents(deltas, dendrogram)
        if callback is not None:
            warn = "".join(f"; {w}" for w in choice.warnings)
            callback.on_event(
                "info",
                f"|Z| = {choice.k} by {choice.description} (runner-up {choice.runner_up}, "
                f"margin {choice.margin:.2f}){warn}",
            )
        return choice.k, "auto"
    return max(2, n_actions), "actions"


def expert_reference(config: RunConfig, episodes: int) -> float | None:
    """Return of the demonstrator that recorded the data (same kind and noise), if shipped."""
    from ilpo.experts.policy import load_expert

    try:
        expert = load_expert(config.env)
    except (ValueError, FileNotFoundError):
        return None
    rng = np.random.default_rng(config.seed + 31_337)
    noise = config.resolved_noise if config.expert == "noisy" else 0.0
    act = expert.actor(config.expert, noise, rng, env_info(config.env).n_actions)
    # The expert acts on vector states: a pixel env's reference is its vector twin's, the
    # same game with the same seeds.
    return float(np.mean(run_episodes(vector_twin(config.env), act, episodes, seed=30_000)))


def cached_references(
    config: RunConfig, data_root: Path | None, expert: bool = True, random: bool = True
) -> tuple[float | None, float | None]:
    """(expert, random) means from ``config.reference_episodes`` cached episodes
    (``ilpo.experts.references``); the expert's is None without a shipped expert."""
    from ilpo.experts.references import reference

    assert config.reference_episodes is not None
    n = config.reference_episodes
    expert_mean = None
    if expert and expert_key(config.env) is not None:
        noise = config.resolved_noise if config.expert == "noisy" else 0.0
        expert_mean = reference(config.env, config.expert, noise, n, root=data_root).mean
    random_mean = (
        reference(config.env, "random", episodes=n, root=data_root).mean if random else None
    )
    return expert_mean, random_mean


def repeat_seeds(config: RunConfig) -> list[int]:
    """Seeds of a run's ``remap.repeats`` remappings (the first is the run's own seed)."""
    return [config.seed + REPEAT_SEED_STRIDE * r for r in range(config.remap.repeats)]


def remap_repeats(
    model: LatentModel | PixelLatentModel,
    config: RunConfig,
    metrics: MetricsSink,
    callback: Callback,
    observation: ObservationMap | None = None,
) -> tuple[list[RemapResult], list[int]]:
    """``config.remap.repeats`` independent remappings of the frozen latent policy.

    Only the first streams its metrics; the others are summarised after the evaluation.
    """
    repeats = config.remap.repeats
    seeds = repeat_seeds(config)
    results = []
    for r, seed in enumerate(seeds):
        sink = metrics if r == 0 else NullSink()
        phase = RepeatedPhase(callback, r, repeats)
        result = remap_actions(
            model, config.env, config.remap, seed=seed, sink=sink, callback=phase,
            log_every=config.log_every, observation=observation,
        )  # fmt: skip
        results.append(result)
    return results, seeds


def evaluate_repeats(
    model: LatentModel | PixelLatentModel,
    config: RunConfig,
    results: list[RemapResult],
    seeds: list[int],
    metrics: MetricsSink,
    callback: Callback,
    observation: ObservationMap | None = None,
) -> dict[str, Any]:
    """``RunSummary`` fields from greedy episodes after each remapping.

    The final return is the mean over all of them.
    """
    returns = []
    for r, (result, seed) in enumerate(zip(results, seeds, strict=True)):
        phase = RepeatedPhase(callback, r, len(results))
        episodes = config.remap.final_episodes
        agent_returns = final_evaluation(
            model, result.arn, config.env, episodes, seed=seed, callback=phase,
            observation=observation,
        )  # fmt: skip
        returns.append(agent_returns)
    return repeat_fields(config, results, seeds, returns, metrics)


def repeat_fields(
    config: RunConfig,
    results: list[RemapResult],
    seeds: list[int],
    returns: list[list[float]],
    metrics: MetricsSink,
) -> dict[str, Any]:
    """``RunSummary`` fields of R remappings and their final greedy episodes' returns."""
    runs, episodes = [], []
    for result, seed, run_returns in zip(results, seeds, returns, strict=True):
        episodes.extend(run_returns)
        runs.append(
            RemapRun(
                seed=seed,
                final_return=float(np.mean(run_returns)),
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
    # by its JSON key: the type checker sees the alias ("return") as the only keyword
    return [CurvePoint.model_validate({"step": step, "return": value}) for step, value in curve]


def start_summary(config: RunConfig) -> dict[str, Any]:
    """The ``RunSummary`` fields known before any phase; the phases add theirs."""
    return {
        "status": "running",
        "config": config.model_dump(mode="json"),
        "env": config.env,
        "method": config.method,
        "expert": config.expert,
        "seed": config.seed,
        "n_actions": env_info(config.env).n_actions,
    }


def score_fields(final_return: float, expert: float | None, random: float) -> dict[str, Any]:
    """The reference returns and the normalized score of a finished run."""
    return {
        "expert_return": expert,
        "random_return": random,
        "normalized_score": normalized_score(final_return, expert, random),
    }


def write_summary(summary: dict[str, Any], out: Path) -> RunSummary:
    """Validates the summary once; a finished run (not ``running``) gets its summary.json."""
    result = RunSummary(**summary)
    if result.status != "running":
        write_summary_file(result, out)
    return result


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
    timer = PhaseTimer()
    # The RunSummary's fields as the phases produce them; validated once at the end.
    summary = start_summary(config)
    # a single run's phases are torch's (ilpo.native's loops serve stacked seeds: run_group)
    summary["native"] = NativeReport(path="torch", reason="a single run: no stacked seeds")
    started = time.perf_counter()
    try:
        run_data = prepare_data(config, data_root, callback, timer)
        summary.update(run_data.summary_fields())
        data, labels = run_data.transitions, run_data.labels
        model = run_data.initial_model(config.seed, config.env, config.network)

        if labels is not None:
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
                probe=run_data.probe,
            )  # fmt: skip
        summary["latent"] = latent_last
        summary["collapse"] = detector.verdict()
        torch.save(model.state_dict(), out / "latent_model.pt")
        if isinstance(model, PixelLatentModel):
            summary["frames"] = write_frame_previews(model, data, out)

        with timer.phase("remap"):
            results, seeds = remap_repeats(model, config, metrics, callback, run_data.observation)
        torch.save(results[0].arn.state_dict(), out / "arn.pt")

        with timer.phase("eval"):
            summary.update(
                evaluate_repeats(
                    model, config, results, seeds, metrics, callback, run_data.observation
                )
            )
            if config.reference_episodes is not None:  # computed once, then read back
                expert, random_mean = cached_references(config, data_root)
                assert random_mean is not None
                random = random_mean
            else:
                expert = expert_reference(config, config.remap.final_episodes)
                random = random_return(vector_twin(config.env), config.remap.final_episodes)
        summary.update(score_fields(summary["final_return"], expert, random))
        summary["status"] = "succeeded"
    except TrainingStopped as stop:
        summary["status"] = "stopped"
        summary["stopped"] = str(stop)
        if isinstance(stop, CollapseStop):  # the collapse policy stopped it: keep the verdict
            summary["collapse"] = stop.detector.verdict()
    finally:
        timer.timings["total"] = round(time.perf_counter() - started, 3)
        summary["timings"] = timer.timings
        metrics.close()
        result = write_summary(summary, out)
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


__all__ = ["CallbackList", "format_summary", "prepare_data", "run_pipeline"]

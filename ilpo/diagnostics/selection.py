"""Expert-data analysis before training: Table 1, cluster-count selection (Fig. 7), figures.

- Table 1 (Sec. 4.2): Procrustes disparity between the state (transition) distance matrix and
  the ground-truth action inequality matrix. Low transition-action disparity is the premise of
  the mode prior. It needs the expert's actions, which only diagnostics read, never training.
- Cluster-count selection (Sec. 6.3, Fig. 7): Ward clusters of the transitions for k =
  k_min..k_max; for each k the disparity transitions-vs-clusters, states-vs-clusters and
  (with actions) clusters-vs-actions. The chosen k is that of ``AnalysisConfig.criterion``
  (``ilpo.diagnostics.kcriteria``: the paper's argmin of transitions-vs-clusters and other
  action-free criteria, each with its runner-up and confidence); every criterion is reported.
  They need transitions only, so ``ilpo run --latents auto`` uses the same code
  (``choose_latents``).
- Clusterability: if transitions-vs-clusters stays at or above ``clusterability_threshold``
  for every k (the paper's Acrobot), the clusters are no useful mode prior: plain ILPO is
  recommended.
- Figure data (Figs. 3, 4, 7) as JSON-ready dicts.

The dendrogram is built once; the whole sweep plus Table 1 costs one pass over the transition
distances and one over the state distances (``ilpo.diagnostics.procrustes``).
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import Field, model_validator

from ilpo.config import FrozenConfig, ObservationSpace, PriorFeatures
from ilpo.data.datasets import Dataset, load_dataset
from ilpo.diagnostics.kcriteria import (
    CRITERIA,
    DEFAULT_CRITERION,
    DESCRIPTIONS,
    KChoice,
    KCriterion,
    all_choices,
    curve_choice,
    point_choice,
)
from ilpo.diagnostics.procrustes import (
    DEFAULT_BLOCK,
    DistanceProducts,
    distance_matrix,
    distance_products,
    inequality_matrix,
    label_label_disparity,
)
from ilpo.priors import Dendrogram, as_points

RESULT_FORMAT = "ilpo-analysis"
#: 2: selection.criterion_name / runner_up / margin / flat / ambiguous, and the top-level
#: ``evidence`` and ``criteria`` (issue 15); the fields of version 1 keep their meaning
#: (chosen_k is the configured criterion's k). The bulky parts sit outside ``selection`` so
#: that the service's job summary (small fields only) keeps the selection headline.
RESULT_VERSION = 2
#: Default of ``AnalysisConfig.clusterability_threshold`` (see its docstring, docs/analysis.md).
CLUSTERABILITY_THRESHOLD = 0.9


class AnalysisConfig(FrozenConfig):
    """Expert-data analysis: Table 1, cluster-count selection (Fig. 7) and figure data."""

    k_min: Annotated[int, Field(ge=2, le=256)] = 2
    """Smallest number of clusters in the selection sweep."""
    k_max: Annotated[int, Field(ge=2, le=256)] = 20
    """Largest number of clusters in the selection sweep (paper Fig. 7: 2 to 20)."""
    criterion: KCriterion = DEFAULT_CRITERION
    """How k is chosen, without actions or the environment: argmin (the paper's argmin of
    transitions-vs-clusters), first_local_min, knee (of the disparity curve), stability (Ward
    cuts under subsampling), calinski_harabasz, silhouette or gap. The default is the one with
    the least regret against the measured return (docs/analysis.md, "Choosing k"); it is also
    what ``ilpo run --latents auto`` uses. Every criterion is reported either way."""
    clusterability_threshold: Annotated[float, Field(gt=0, le=1)] = CLUSTERABILITY_THRESHOLD
    """The transitions count as not clusterable (mode prior unlikely to help, use plain ILPO)
    when the transitions-vs-clusters disparity is at least this for every k."""
    heatmap_samples: Annotated[int, Field(ge=0, le=2000)] = 200
    """Distance-matrix heatmaps (Fig. 3) of this many first samples; 0 for none."""
    pca_samples: Annotated[int, Field(ge=0, le=100_000)] = 3000
    """Points of the 2-D PCA of transitions (Fig. 4), a seeded random subset; 0 for none."""
    max_samples: Annotated[int, Field(ge=2, le=10_000_000)] | None = None
    """Analyse a seeded random subset of at most this many transitions (paper Table 1: 5,000);
    empty for all of them."""
    seed: Annotated[int, Field(ge=0, le=2**31 - 1)] = 0
    """Seed of the subsets (max_samples, pca_samples)."""
    block_size: Annotated[int, Field(ge=16, le=8192)] = DEFAULT_BLOCK
    """Rows and columns per tile of the distance matrices (memory and speed only, not results)."""
    workers: Annotated[int, Field(ge=1, le=64)] = 1
    """Threads over distance tiles (useful only on idle cores)."""
    pixel_points: Literal["images", "vector"] = "images"
    """For pixel datasets: 'images' analyses the image transitions after the fixed reduction
    of ilpo.data.pixels (4x4 mean pooling, PCA to 50 dimensions); 'vector' the underlying
    vector states kept in a rendered dataset for diagnostics."""

    observation: ObservationSpace = "raw"
    """The space of the states analysed, as a run's ``observation`` setting: raw, expert (the
    expert's VecNormalize statistics) or standardized (the dataset's mean and std)."""
    prior_features: PriorFeatures = "raw"
    """What is clustered, as a run's ``prior_features``: raw deltas, standardized deltas, or
    no-binary (standardized, without 0/1 state dimensions)."""

    @model_validator(mode="after")
    def _k_range(self) -> AnalysisConfig:
        if self.k_min > self.k_max:
            raise ValueError(f"k_min={self.k_min} is above k_max={self.k_max}")
        return self


# ------------------------------------------------------------------------------------ sweep


@dataclass(frozen=True)
class Sweep:
    """Disparities of the cluster cuts k_min..k_max, plus Table 1 when actions were given."""

    ks: list[int]
    transitions_vs_clusters: list[float]
    states_vs_clusters: list[float] | None
    clusters_vs_actions: list[float] | None
    transition_action: float | None
    state_action: float | None
    fine_labels: np.ndarray
    """Cluster labels at k_max; the labels at k are ``maps[k][fine_labels]``."""
    maps: dict[int, np.ndarray]

    @property
    def chosen_k(self) -> int:
        """The paper's argmin (Sec. 6.3); ``choose`` applies any criterion."""
        return choose_k(self.ks, self.transitions_vs_clusters)

    def choose(self, criterion: KCriterion, points: np.ndarray, seed: int = 0) -> KChoice:
        """The choice of ``criterion`` on this sweep (``points``: the clustered transitions)."""
        return curve_choice(criterion, self.ks, self.transitions_vs_clusters) or point_choice(
            criterion, points, self.ks, self.all_labels(), seed
        )

    def all_labels(self) -> dict[int, np.ndarray]:
        return {k: self.labels(k) for k in self.ks}

    def labels(self, k: int) -> np.ndarray:
        if k not in self.maps:
            raise ValueError(f"k={k} is outside the sweep {self.ks[0]}..{self.ks[-1]}")
        return self.maps[k][self.fine_labels]


def check_k_range(n: int, k_min: int, k_max: int) -> None:
    """Clear messages for a sweep that cannot run on n transitions."""
    if k_min < 2:
        raise ValueError(f"k_min={k_min}: the sweep needs at least 2 clusters")
    if k_min > k_max:
        raise ValueError(f"k_min={k_min} is above k_max={k_max}")
    if n < k_max + 1:
        raise ValueError(
            f"{n} transitions are too few for up to k_max={k_max} clusters: "
            f"need at least {k_max + 1}"
        )


def choose_k(ks: list[int], transitions_vs_clusters: list[float]) -> int:
    """argmin of the transitions-vs-clusters disparity (Sec. 6.3); ties go to the smaller k."""
    if not ks or len(ks) != len(transitions_vs_clusters):
        raise ValueError("need one disparity per k")
    return int(ks[int(np.argmin(np.asarray(transitions_vs_clusters)))])


def sweep_disparities(
    deltas: np.ndarray,
    k_min: int = 2,
    k_max: int = 20,
    *,
    states: np.ndarray | None = None,
    actions: np.ndarray | None = None,
    dendrogram: Dendrogram | None = None,
    block_size: int = DEFAULT_BLOCK,
    workers: int = 1,
    timings: dict[str, float] | None = None,
) -> Sweep:
    """All cluster-count curves (and Table 1 with ``actions``) in one pass per distance matrix.

    The cut at k_max and the actions are the label sets of each pass; every coarser cut is a
    union of k_max clusters, so its products are sums of columns (no further pass).
    """
    trans = as_points(deltas, "transitions")
    n = trans.shape[0]
    check_k_range(n, k_min, k_max)
    if actions is not None:
        actions = np.asarray(actions).reshape(-1)
        if actions.shape[0] != n:
            raise ValueError(f"{actions.shape[0]} actions for {n} transitions")
    if states is not None:
        states = as_points(states, "states")
        if states.shape[0] != n:
            raise ValueError(f"{states.shape[0]} states for {n} transitions")
    timings = timings if timings is not None else {}

    start = time.perf_counter()
    if dendrogram is None:
        dendrogram = Dendrogram(trans)
    elif dendrogram.n != n:
        raise ValueError(f"dendrogram of {dendrogram.n} samples for {n} transitions")
    fine, maps = dendrogram.nested_cuts(k_max)
    timings["dendrogram"] = time.perf_counter() - start
    ks = list(range(k_min, k_max + 1))
    label_sets = [fine] if actions is None else [fine, actions]
    # Actions may all be equal (a trivial expert): then no action disparity is defined.
    action_spread = actions is not None and np.unique(actions).size > 1

    start = time.perf_counter()
    trans_prod = distance_products(trans, label_sets, block_size, workers)
    timings["transitions_pass"] = time.perf_counter() - start
    if trans_prod.centred_frob_sq <= 0:
        raise ValueError("all transitions are equal: nothing to cluster")
    trans_curve = trans_prod.disparities(0, [maps[k] for k in ks])

    state_curve: list[float] | None = None
    state_action: float | None = None
    state_prod: DistanceProducts | None = None
    if states is not None:
        start = time.perf_counter()
        state_prod = distance_products(states, label_sets, block_size, workers)
        timings["states_pass"] = time.perf_counter() - start
        if state_prod.centred_frob_sq > 0:
            state_curve = state_prod.disparities(0, [maps[k] for k in ks])
            if action_spread:
                state_action = state_prod.disparity(1)

    action_curve: list[float] | None = None
    transition_action: float | None = None
    if actions is not None and action_spread:
        transition_action = trans_prod.disparity(1)
        action_curve = [label_label_disparity(maps[k][fine], actions) for k in ks]
    return Sweep(
        ks=ks,
        transitions_vs_clusters=trans_curve,
        states_vs_clusters=state_curve,
        clusters_vs_actions=action_curve,
        transition_action=transition_action,
        state_action=state_action,
        fine_labels=fine,
        maps=maps,
    )


def select_latents(
    deltas: np.ndarray, k_min: int = 2, k_max: int = 20, criterion: KCriterion = "argmin"
) -> int:
    """The k of ``criterion`` on the transitions alone; by default the paper's argmin (Sec. 6.3),
    which ``experiments/k_grid.py`` records as the pre-issue-15 selection. ``ilpo run --latents
    auto`` uses ``choose_latents`` (the configured criterion)."""
    return sweep_disparities(deltas, k_min, k_max).choose(criterion, deltas).k


def choose_latents(
    points: np.ndarray,
    dendrogram: Dendrogram | None = None,
    config: AnalysisConfig | None = None,
) -> KChoice:
    """``ilpo run --latents auto``: the choice of ``config.criterion`` (default: the
    ``AnalysisConfig`` default, ``kcriteria.DEFAULT_CRITERION``) with its evidence, from the
    prior's points only (never the actions)."""
    config = config or AnalysisConfig()
    sweep = sweep_disparities(
        points, config.k_min, config.k_max, dendrogram=dendrogram, block_size=config.block_size
    )
    return sweep.choose(config.criterion, points, config.seed)


#: The criteria as a sentence names them (the verdict's message).
CRITERION_NAMES: dict[str, str] = {
    "argmin": "the lowest transitions-vs-clusters disparity",
    "first_local_min": "the first local minimum of the transitions-vs-clusters disparity",
    "knee": "the knee of the transitions-vs-clusters disparity",
    "stability": "the most stable Ward cut under subsampling",
    "calinski_harabasz": "the Calinski-Harabasz index",
    "silhouette": "the silhouette score",
    "gap": "the gap statistic",
    "empirical": "the best measured remapping return",
}


def clusterability(
    ks: list[int],
    transitions_vs_clusters: list[float],
    threshold: float = CLUSTERABILITY_THRESHOLD,
    chosen: int | None = None,
    evidence: KChoice | None = None,
) -> dict[str, Any]:
    """Verdict on whether a mode prior can help: no k brings the disparity below ``threshold``.
    ``chosen``: the k the recommendation names (default: the argmin); ``evidence``: the choice
    of the criterion that named it, whose name and confidence the message states (the lowest
    disparity and the chosen k are two facts, not one: issue 29 item 2)."""
    best = choose_k(ks, transitions_vs_clusters) if chosen is None else int(chosen)
    if evidence is not None:
        best = evidence.k
    low = float(min(transitions_vs_clusters))
    low_k = choose_k(ks, transitions_vs_clusters)
    ok = low < threshold
    span = f"k={ks[0]}..{ks[-1]}"
    uncertain = evidence is not None and (evidence.ambiguous or evidence.flat)
    if evidence is None:
        decided = f"the lowest disparity is at k={low_k}"
    else:
        name = CRITERION_NAMES.get(evidence.criterion, evidence.criterion.replace("_", " "))
        decided = f"{name} chooses k={best}"
        if uncertain:
            runner = "" if evidence.runner_up is None else f", runner-up k={evidence.runner_up}"
            decided += f" with low confidence (margin {evidence.margin:.2f}{runner})"
    if ok:
        message = (
            f"transitions cluster: the transitions-vs-clusters disparity falls to {low:.3f} "
            f"(at k={low_k}), below {threshold:g}; {decided}; a mode prior (ILPO-MP) with "
            f"{best} latent actions is expected to help"
            + (", though another k may do as well" if uncertain else "")
        )
    else:
        message = (
            f"transitions do not cluster: the transitions-vs-clusters disparity stays at or above "
            f"{threshold:g} for every {span} (lowest {low:.3f}); a mode prior is unlikely to help, "
            "use plain ILPO (the paper's Acrobot case, Secs. 6.2, 6.3)"
        )
    return {
        "clusterable": ok,
        "threshold": float(threshold),
        "min_disparity": low,
        "min_disparity_k": low_k,
        "best_k": best,
        "criterion": None if evidence is None else evidence.criterion,
        "confidence": "low" if uncertain else "high",
        "recommendation": "ilpo-mp" if ok else "ilpo",
        "message": message,
    }


# ---------------------------------------------------------------------------------- figures


def distance_heatmaps(
    states: np.ndarray, deltas: np.ndarray, actions: np.ndarray | None, samples: int
) -> dict[str, Any]:
    """Fig. 3: distance matrices of the first ``samples`` states, transitions and actions."""
    m = min(samples, len(states))
    return {
        "samples": m,
        "states": _rounded(distance_matrix(states[:m])),
        "transitions": _rounded(distance_matrix(deltas[:m])),
        "actions": None
        if actions is None
        else inequality_matrix(np.asarray(actions[:m])).astype(int).tolist(),
        "action_matrix": "1 where the actions differ, 0 where equal",
    }


def pca_projection(
    deltas: np.ndarray,
    samples: int,
    seed: int,
    *,
    actions: np.ndarray | None = None,
    clusters: np.ndarray | None = None,
    k: int | None = None,
) -> dict[str, Any]:
    """Fig. 4: the transitions projected on their first two principal components.

    The components come from all transitions; only a seeded random subset (in data order) of
    ``samples`` points is returned. Each component's sign makes its largest loading positive.
    """
    x = as_points(deltas, "transitions")
    n, d = x.shape
    centred = x - x.mean(axis=0)
    cov = centred.T @ centred / max(n - 1, 1)
    values, vectors = np.linalg.eigh(cov)
    order = np.argsort(values)[::-1][:2]
    values, vectors = np.clip(values[order], 0.0, None), vectors[:, order]
    if d == 1:  # a second axis of zeros keeps the shape fixed
        values, vectors = np.append(values, 0.0), np.hstack([vectors, np.zeros((1, 1))])
    flip = np.sign(vectors[np.argmax(np.abs(vectors), axis=0), np.arange(2)])
    vectors = vectors * np.where(flip == 0, 1.0, flip)
    total = float(np.trace(cov))
    idx = _subset(n, samples, seed)
    coords = centred[idx] @ vectors
    return {
        "samples": int(idx.size),
        "indices": idx.tolist(),
        "x": _rounded(coords[:, 0]),
        "y": _rounded(coords[:, 1]),
        "explained_variance_ratio": [float(v / total) if total > 0 else 0.0 for v in values],
        "components": _rounded(vectors.T),
        "actions": None if actions is None else np.asarray(actions)[idx].astype(int).tolist(),
        "clusters": None if clusters is None else np.asarray(clusters)[idx].astype(int).tolist(),
        "k": k,
    }


# --------------------------------------------------------------------------------- analysis


def analyze_dataset(dataset: Dataset, config: AnalysisConfig | None = None) -> dict[str, Any]:
    """Everything of ``analysis.json`` for a loaded dataset (no files are written)."""
    config = config or AnalysisConfig()
    t0 = time.perf_counter()
    tr = dataset.transitions
    n_total = len(tr)
    notes: list[str] = []
    states_all, deltas_all = _analysis_points(dataset, config.pixel_points, notes)
    if config.observation != "raw" or config.prior_features != "raw":
        states_all, deltas_all = _setting_points(dataset, states_all, deltas_all, config, notes)
    actions_all = dataset.ground_truth_actions()

    idx = _subset(n_total, config.max_samples or n_total, config.seed)
    if idx.size < n_total:
        notes.append(f"analysed a seeded random subset of {idx.size} of {n_total} transitions")
    states, deltas = states_all[idx], deltas_all[idx]
    actions = None if actions_all is None else actions_all[idx]
    check_k_range(idx.size, config.k_min, config.k_max)
    if actions is None:
        notes.append(
            "the dataset has no ground-truth actions: Table 1 and clusters-vs-actions are skipped"
        )
    elif np.unique(actions).size < 2:
        notes.append("the expert took a single action: action disparities are undefined, skipped")

    timings: dict[str, float] = {}
    sweep = sweep_disparities(
        deltas,
        config.k_min,
        config.k_max,
        states=states,
        actions=actions,
        block_size=config.block_size,
        workers=config.workers,
        timings=timings,
    )
    if sweep.states_vs_clusters is None:
        notes.append("all states are equal: states-vs-clusters is undefined, skipped")
    start = time.perf_counter()
    # Every criterion on the same cuts (seconds: the costly ones use bounded subsets).
    choices = all_choices(
        deltas,
        sweep.ks,
        sweep.transitions_vs_clusters,
        sweep.all_labels(),
        seed=config.seed,
    )
    timings["criteria"] = time.perf_counter() - start
    evidence = choices[config.criterion]
    gap = choices["gap"]
    if gap.flat and config.criterion != "gap":
        notes.append(
            "the gap statistic finds no cluster structure (k=1 fits as well as any k): "
            "treat the chosen k with caution"
        )
    chosen = evidence.k
    verdict = clusterability(
        sweep.ks, sweep.transitions_vs_clusters, config.clusterability_threshold, chosen, evidence
    )
    chosen_labels = sweep.labels(chosen)

    start = time.perf_counter()
    figures: dict[str, Any] = {}
    if config.heatmap_samples > 0:
        figures["distance_matrices"] = distance_heatmaps(
            states_all, deltas_all, actions_all, config.heatmap_samples
        )
    if config.pca_samples > 0:
        figures["pca"] = pca_projection(
            deltas,
            config.pca_samples,
            config.seed,
            actions=actions,
            clusters=chosen_labels,
            k=chosen,
        )
    timings["figures"] = time.perf_counter() - start

    table1 = None
    if sweep.transition_action is not None:
        table1 = {
            "state_action": sweep.state_action,
            "transition_action": sweep.transition_action,
            "samples": int(idx.size),
        }
    meta = dataset.metadata
    timings["total"] = time.perf_counter() - t0
    return {
        "format": RESULT_FORMAT,
        "version": RESULT_VERSION,
        "dataset": {
            "env_id": meta.env_id,
            "expert": meta.expert,
            "noise": meta.noise,
            "seed": meta.seed,
            "size": n_total,
            "samples": int(idx.size),
            "obs_shape": list(meta.obs_shape),
            "n_episodes": meta.n_episodes,
            "has_actions": actions_all is not None,
            "n_actions": meta.n_actions,
        },
        "config": config.model_dump(),
        "table1": table1,
        "selection": {
            "k": sweep.ks,
            "transitions_vs_clusters": sweep.transitions_vs_clusters,
            "states_vs_clusters": sweep.states_vs_clusters,
            "clusters_vs_actions": sweep.clusters_vs_actions,
            "chosen_k": chosen,
            "criterion": DESCRIPTIONS[config.criterion],
            "criterion_name": config.criterion,
            "runner_up": evidence.runner_up,
            "margin": evidence.margin,
            "flat": evidence.flat,
            "ambiguous": evidence.ambiguous,
            "cluster_sizes": np.bincount(chosen_labels, minlength=chosen).tolist(),
        },
        "evidence": evidence.model_dump(),
        "criteria": {name: choices[name].model_dump() for name in CRITERIA},
        "clusterability": verdict,
        "figures": figures,
        "notes": notes,
        "timings_s": {key: round(value, 3) for key, value in timings.items()},
    }


def run_analysis(
    dataset_path: str | Path, out_dir: str | Path, config: AnalysisConfig | None = None
) -> dict[str, Any]:
    """``ilpo analyze``: analyses a dataset file and writes ``out_dir``/analysis.json, report.txt.

    Everything is computed before anything is written, then the files are written into a
    temporary directory next to ``out_dir`` and moved in (a rename when ``out_dir`` is new), so
    an error leaves ``out_dir`` as it was.
    """
    dataset_path, out_dir = Path(dataset_path), Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise ValueError(f"output {out_dir} exists and is not a directory")
    result = analyze_dataset(load_dataset(dataset_path), config)
    result["dataset"]["path"] = str(dataset_path)
    files = {
        "analysis.json": json.dumps(result, allow_nan=False, separators=(",", ":")),
        "report.txt": format_report(result) + "\n",
    }
    _write_dir_atomically(out_dir, files)
    return result


def format_report(result: dict[str, Any]) -> str:
    """A short human-readable summary of ``analysis.json``."""
    ds, sel, verdict = result["dataset"], result["selection"], result["clusterability"]
    name = ds.get("path") or ds.get("env_id") or "dataset"
    expert = f", {ds['expert']} expert" if ds.get("expert") else ""
    lines = [
        f"Analysis of {name} ({ds.get('env_id') or 'unknown env'}{expert}): "
        f"{ds['samples']} of {ds['size']} transitions, observations {tuple(ds['obs_shape'])}",
        "",
    ]
    t1 = result.get("table1")
    if t1:
        lines += [
            "Table 1, Procrustes disparity (0 = same structure, 1 = unrelated):",
            f"  state-action       {_fmt(t1['state_action'])}",
            f"  transition-action  {_fmt(t1['transition_action'])}",
            "",
        ]
    span = f"k={sel['k'][0]}..{sel['k'][-1]}"
    lines.append(f"Cluster-count selection (Ward clusters of s' - s, {span}), disparities:")
    lines.append("    k  trans-clusters  states-clusters  clusters-actions")
    columns = [sel[key] for key in ("transitions_vs_clusters", "states_vs_clusters")]
    columns.append(sel["clusters_vs_actions"])
    for i, k in enumerate(sel["k"]):
        vals = [_fmt(None if col is None else col[i]) for col in columns]
        mark = "  <- chosen" if k == sel["chosen_k"] else ""
        lines.append(f"  {k:3d}  {vals[0]:>14}  {vals[1]:>15}  {vals[2]:>16}{mark}")
    lines += ["", *format_evidence(result.get("criteria"), result.get("evidence"))]
    lines += [
        "",
        f"Chosen number of latent actions: {sel['chosen_k']} ({sel['criterion']})",
        f"Clusterability: {verdict['message']}",
        f"Recommended method: {verdict['recommendation']}",
    ]
    lines += [f"Note: {note}" for note in result.get("notes", [])]
    return "\n".join(lines)


def format_evidence(criteria: dict[str, Any] | None, evidence: dict[str, Any] | None) -> list[str]:
    """Each criterion's k, runner-up and confidence, the one of ``evidence`` marked, and the
    recommendation with its warnings (``analysis.json`` version 2; nothing for version 1)."""
    lines = []
    used = evidence["criterion"] if evidence else None
    if criteria:
        lines.append("Cluster-count criteria (action-free; * = the configured one):")
        lines.append("  criterion           k  runner-up  margin  warnings")
    for name, c in (criteria or {}).items():
        mark = "*" if name == used else " "
        ru = "-" if c["runner_up"] is None else str(c["runner_up"])
        flag = "flat" if c["flat"] else "ambiguous" if c["ambiguous"] else ""
        lines.append(f" {mark}{name:<18} {c['k']:2d}  {ru:>9}  {c['margin']:6.2f}  {flag}")
    ev = evidence
    if ev:
        ru = "none" if ev["runner_up"] is None else f"k = {ev['runner_up']}"
        confidence = "low" if ev["ambiguous"] else "high"
        lines.append(
            f"Recommendation: k = {ev['k']} by {ev['criterion']}; runner-up {ru}; margin "
            f"{ev['margin']:.2f} (confidence {confidence})"
        )
        lines += [f"Warning: {w}" for w in ev["warnings"]]
    return lines


# ---------------------------------------------------------------------------------- helpers


def _analysis_points(
    dataset: Dataset, pixel_points: str, notes: list[str]
) -> tuple[np.ndarray, np.ndarray]:
    """(states, transitions) as (n, d) points; pixel data reduced, never n x 8192 floats."""
    from ilpo.data.pixels import is_pixel_data, reduce_states, reduce_transitions

    tr = dataset.transitions
    if not is_pixel_data(tr):
        return tr.states.reshape(len(tr), -1), tr.deltas
    if pixel_points == "vector":
        if dataset.vector_states is None or dataset.vector_next_states is None:
            raise ValueError(
                "pixel_points='vector' needs a rendered pixel dataset with vector_states"
            )
        notes.append("pixel dataset: analysed its underlying vector states (diagnostics)")
        return dataset.vector_states, dataset.vector_next_states - dataset.vector_states
    deltas, red_t = reduce_transitions(tr)
    states, red_s = reduce_states(tr)
    notes.append(
        f"pixel dataset: images reduced by 4x4 mean pooling and PCA to {deltas.shape[1]} "
        f"dimensions (explained variance: transitions {red_t.explained_variance_ratio:.3f}, "
        f"states {red_s.explained_variance_ratio:.3f})"
    )
    return states, deltas


def _setting_points(
    dataset: Dataset,
    states: np.ndarray,
    deltas: np.ndarray,
    config: AnalysisConfig,
    notes: list[str],
) -> tuple[np.ndarray, np.ndarray]:
    """(states, transitions) in the run settings' space: the observation map on s and s', then
    the prior features of the deltas (what a run with these settings clusters)."""
    from ilpo.data.pixels import is_pixel_data
    from ilpo.experts.normalization import observation_map
    from ilpo.priors import prior_features

    if is_pixel_data(dataset.transitions) and config.pixel_points == "images":
        raise ValueError("observation and prior_features settings apply to vector data only")
    env_id = dataset.metadata.env_id
    if config.observation != "raw" and env_id is None:
        raise ValueError("observation settings need the dataset's environment id")
    raw_states = states
    obs_map = observation_map(config.observation, env_id or "", states)
    if obs_map is not None:
        mapped = obs_map.apply(states)
        deltas = (obs_map.apply(states + deltas) - mapped).astype(np.float32)
        states = mapped
    points = prior_features(deltas, config.prior_features, raw_states)
    notes.append(
        f"settings: observation {config.observation}, prior features {config.prior_features}"
    )
    return states, np.asarray(points, dtype=np.float64)


def settings_table(dataset: Dataset, config: AnalysisConfig | None = None) -> list[dict[str, Any]]:
    """Table 1 (state-action, transition-action disparities) and the chosen k (Table 2) under
    every observation space and prior-feature setting that applies to the dataset."""
    from ilpo.experts.normalization import check_observation_space

    config = config or AnalysisConfig()
    rows: list[dict[str, Any]] = []
    for observation in ("raw", "expert", "standardized"):
        try:
            check_observation_space(observation, dataset.metadata.env_id or "")
        except ValueError as exc:
            rows.append({"observation": observation, "prior_features": "-", "skipped": str(exc)})
            continue
        for features in ("raw", "standardized", "no-binary"):
            setting = config.model_copy(
                update={"observation": observation, "prior_features": features,
                        "heatmap_samples": 0, "pca_samples": 0}
            )  # fmt: skip
            result = analyze_dataset(dataset, setting)
            table1 = result["table1"] or {}
            rows.append(
                {
                    "observation": observation,
                    "prior_features": features,
                    "state_action": table1.get("state_action"),
                    "transition_action": table1.get("transition_action"),
                    "chosen_k": result["selection"]["chosen_k"],
                }
            )
    return rows


def format_settings_table(rows: list[dict[str, Any]]) -> str:
    lines = ["observation   prior features  state-action  transition-action  k"]
    for row in rows:
        if "skipped" in row:
            lines.append(f"{row['observation']:<13} (skipped: {row['skipped']})")
            continue
        sa, ta = row["state_action"], row["transition_action"]
        sa_text = "-" if sa is None else f"{sa:.3f}"
        ta_text = "-" if ta is None else f"{ta:.3f}"
        lines.append(
            f"{row['observation']:<13} {row['prior_features']:<15} {sa_text:>12}  "
            f"{ta_text:>17}  {row['chosen_k']}"
        )
    return "\n".join(lines)


def _subset(n: int, size: int, seed: int) -> np.ndarray:
    """Sorted seeded random subset of range(n) of at most ``size`` (all of it when size >= n)."""
    if size >= n:
        return np.arange(n)
    rng = np.random.default_rng(seed)
    return np.sort(rng.choice(n, size=size, replace=False))


def _rounded(values: np.ndarray, digits: int = 5) -> float | list[Any]:
    """Nested lists of floats with ``digits`` significant digits (keeps the JSON small); a
    0-d array's float."""
    arr = np.asarray(values, dtype=np.float64)
    if arr.ndim == 0:
        return float(f"{arr:.{digits}g}")
    return [_rounded(row, digits) if arr.ndim > 1 else float(f"{row:.{digits}g}") for row in arr]


def _fmt(value: float | None) -> str:
    # Rounding can leave -1e-16 for identical structure: show it as 0.
    return "-" if value is None else f"{max(value, 0.0):.4f}"


def _write_dir_atomically(out_dir: Path, files: dict[str, str]) -> None:
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.tmp-", dir=out_dir.parent))
    try:
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o777 & ~umask)  # mkdtemp's 0700 would stick to a renamed out_dir
        for name, text in files.items():
            (tmp / name).write_text(text, encoding="utf-8")
        if not out_dir.exists():
            try:
                os.rename(tmp, out_dir)
                return
            except OSError:  # created meanwhile: fall through to moving file by file
                pass
        out_dir.mkdir(parents=True, exist_ok=True)
        for name in files:
            os.replace(tmp / name, out_dir / name)  # each file appears whole
    finally:
        shutil.rmtree(tmp, ignore_errors=True)

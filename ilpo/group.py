"""A group of runs that differ only in their seed: the unit a sweep's workers take.

Reference implementation: one ``run_pipeline`` per seed, in order. Each member writes the
same files as ``ilpo run`` into its own directory.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from ilpo.callbacks import Callback
from ilpo.config import RunConfig
from ilpo.pipeline import run_pipeline
from ilpo.sinks import MetricsSink
from ilpo.summary import RunSummary


def run_group(
    config: RunConfig,
    seeds: Sequence[int],
    out_dirs: Sequence[Path],
    *,
    sinks: Sequence[MetricsSink | None] | None = None,
    callbacks: Sequence[Callback | None] | None = None,
    data_root: Path | None = None,
) -> list[RunSummary]:
    """Member i == run_pipeline(config with seed=seeds[i], out_dirs[i], sink=sinks[i],
    callback=callbacks[i]); writes the same files per member (metrics.jsonl, summary.json,
    latent_model.pt, arn.pt). A member's callback returning False stops only that member."""
    n = len(seeds)
    if len(out_dirs) != n:
        raise ValueError(f"{n} seeds but {len(out_dirs)} output directories")
    sinks = list(sinks) if sinks is not None else [None] * n
    callbacks = list(callbacks) if callbacks is not None else [None] * n
    if len(sinks) != n or len(callbacks) != n:
        raise ValueError("run_group: sinks and callbacks need one entry per seed")
    return [
        run_pipeline(
            config.model_copy(update={"seed": int(seed)}),
            Path(out),
            sink=sink,
            callback=callback,
            data_root=data_root,
        )
        for seed, out, sink, callback in zip(seeds, out_dirs, sinks, callbacks, strict=True)
    ]

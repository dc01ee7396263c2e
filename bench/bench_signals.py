"""Cost of the collapse signals in the latent-learning loop (docs/diagnostics.md).

Times ``ilpo.training.single.learn_latent_policy`` (and the 12-seed ensemble loop) on CartPole-sized
data at the paper's batch of 32, with the window signals and the ground-truth probe, against
a baseline measured in the same run where ``LatentWindow`` is replaced by a no-op (no per-step
accumulation, no window signals) and there is no probe. Prints steps per second and the
ratio. Target: the signals cost at most ~10% of a step.

    .venv/bin/python bench/bench_signals.py [--steps 1500] [--log-every 10]
"""

from __future__ import annotations

import argparse
import statistics
import time
from typing import Any

import numpy as np
import torch

import ilpo.training.ensemble
import ilpo.training.single
from ilpo.config import CollapseConfig, LatentConfig
from ilpo.data.datasets import Transitions
from ilpo.diagnostics.probe import ActionProbe
from ilpo.diagnostics.signals import LatentWindow
from ilpo.networks.vector import seeded_latent_model
from ilpo.training.callbacks import Callback
from ilpo.training.ensemble import LatentEnsemble, learn_latent_policy_ensemble
from ilpo.training.sinks import NullSink


class NoSignals:
    """The baseline: no per-step accumulation and no window signals."""

    def __init__(
        self, n_latents: int, dead_after: int, shape: tuple[int, ...] = (), *_: Any
    ) -> None:
        self.shape = shape

    def add(self, *args: Any) -> None:
        pass

    def flush(self, *args: Any) -> dict[str, torch.Tensor]:
        return {"perplexity": torch.ones(self.shape, dtype=torch.float64)}  # one healthy value


def data(n: int, obs: int = 4) -> Transitions:
    rng = np.random.default_rng(0)
    states = rng.normal(size=(n, obs)).astype(np.float32)
    nexts = states + 0.1 * rng.normal(size=(n, obs)).astype(np.float32)
    return Transitions(states, nexts, np.zeros(n, dtype=np.int64))


def run(steps: int, log_every: int, signals: bool, seeds: int) -> float:
    transitions = data(steps * 32)
    config = LatentConfig(epochs=1)
    collapse = CollapseConfig()
    cls = LatentWindow if signals else NoSignals
    ilpo.training.single.LatentWindow = cls  # type: ignore[misc,assignment]
    ilpo.training.ensemble.LatentWindow = cls  # type: ignore[misc,assignment]
    probe = None
    if signals:
        idx = np.arange(512)
        probe = ActionProbe(
            torch.as_tensor(transitions.states[idx]), np.asarray(idx % 2, dtype=np.int64)
        )
    start = time.perf_counter()
    if seeds == 1:
        model = seeded_latent_model(0, 4, 2)
        ilpo.training.single.learn_latent_policy(
            model, transitions, config, collapse, seed=0, sink=NullSink(), callback=Callback(),
            log_every=log_every, probe=probe,
        )  # fmt: skip
    else:
        ensemble = LatentEnsemble.from_seeds(list(range(seeds)), 4, 2)
        learn_latent_policy_ensemble(
            ensemble, transitions, config, collapse, seeds=list(range(seeds)),
            sinks=[NullSink()] * seeds, callbacks=[Callback()] * seeds, log_every=log_every,
            probe=probe,
        )  # fmt: skip
    return steps / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=1500)
    parser.add_argument("--log-every", type=int, default=10)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    torch.set_num_threads(1)
    for seeds in (1, 12):
        rates = {True: [], False: []}
        for _ in range(args.repeats):
            for signals in (False, True):
                rates[signals].append(run(args.steps, args.log_every, signals, seeds))
        base, with_signals = statistics.median(rates[False]), statistics.median(rates[True])
        print(
            f"{seeds:>2} seed(s): {with_signals:7.0f} steps/s with the signals and the probe, "
            f"{base:7.0f} without (baseline, same run): ratio {with_signals / base:.3f}"
        )


if __name__ == "__main__":
    main()

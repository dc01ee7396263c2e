"""Table 1 and Table 2 under the settings that could explain why ours differ from the paper's.

For every paper environment with a shipped expert, the analysis of ``ilpo analyze`` (Procrustes
state-action and transition-action disparities, the cluster-count sweep k = 2..20 and its
chosen k) on the paper's setting and on one change at a time:

- samples: a random 5,000 of the 50,000 recorded transitions (the paper's), the first 5,000
  (the first episodes), all 50,000, and other random 5,000 (subset seeds 1..3);
- states: raw (the paper's) or standardized per dimension (z-scores over the recording);
- the expert: deterministic (Table 1's) or noisy (20% random actions);
- LunarLander: recorded in its stochastic variant (wind and turbulence; the paper's Fig. 7
  caption says its LunarLander data came from a stochastic environment), and without the two
  leg-contact flags;
- CartPole: experts of PPO seeds 1 and 2 (RL Zoo's budget, about 20 s each on an idle core:
  the only expert cheap enough to retrain on this machine);
- the setup the paper most likely ran (issue 27), where the expert normalised what it saw
  (MountainCar, Acrobot): the states in the expert's VecNormalize space (``expert``,
  ``expert-50k``) and, for MountainCar, the noisy expert at the noise that scores the paper's
  noisy return (``noisy-paper-expert-50k``); ``ilpo.paper.variants.as_likely_rows`` puts them
  in the paper setting's place for the claims "as most likely run".

Rows go to ``--out`` (``table_variants.json``: ``ilpo.paper.claims.TableVariant`` rows, and
``table_variants.md``); rows already there are kept (the script resumes).

    nice -n 10 python experiments/table_variants.py
    python experiments/table_variants.py --envs CartPole-v1 --quick   # the 5,000-sample rows only
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
from pydantic import TypeAdapter

from ilpo.config import DatasetConfig, ExpertTrainConfig
from ilpo.data.datasets import Dataset, Transitions, dataset_cache_dir, get_dataset, load_dataset
from ilpo.diagnostics.selection import AnalysisConfig, analyze_dataset
from ilpo.environments.observation import ObservationSpace
from ilpo.experts.references import PAPER_NOISY_RETURNS, calibrated_noise
from ilpo.paper.claims import PAPER_TABLE1, PAPER_TABLE2, TableVariant, table_reasons
from ilpo.paper.variants import changed_envs

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_OUT = ROOT / "experiments" / "results" / "tables"
ROWS = TypeAdapter(list[TableVariant])
SIZE = 50_000
PAPER_SAMPLES = 5_000
LEG_FLAGS = [6, 7]
"""LunarLander's two leg-contact dimensions (0 or 1)."""
EXPERT_SEEDS = (1, 2)


@dataclasses.dataclass(frozen=True)
class Variant:
    env: str
    variant: str
    label: str
    expert: str = "deterministic"
    data_env: str | None = None
    samples: int | None = PAPER_SAMPLES
    """None: all transitions."""
    subset: str = "random"
    subset_seed: int = 0
    standardized: bool = False
    dropped_dims: tuple[int, ...] = ()
    expert_seed: int = 0
    observation: ObservationSpace = "raw"
    noise: float | None = None

    @property
    def full(self) -> bool:
        return self.samples is None


def variants(envs: list[str]) -> Iterator[Variant]:
    likely = changed_envs(envs)
    for env in envs:
        yield Variant(env, "paper", "paper setting (raw, random 5,000)")
        yield Variant(env, "first-5k", "first 5,000 transitions", subset="first")
        for s in (1, 2, 3):
            yield Variant(env, f"subset-{s}", f"another random 5,000 (seed {s})", subset_seed=s)
        yield Variant(env, "standardized", "standardized states, random 5,000", standardized=True)
        yield Variant(env, "noisy", "noisy expert, random 5,000", expert="noisy")
        if env == "LunarLander-v3":
            stoch = "ilpo/LunarLanderStochastic-v3"
            yield Variant(env, "stochastic", "stochastic LunarLander, random 5,000", data_env=stoch)
            yield Variant(env, "no-leg-flags", "without the leg flags, random 5,000",
                          dropped_dims=tuple(LEG_FLAGS))  # fmt: skip
            # the two that move it most, together, and with the stochastic recording
            yield Variant(env, "no-leg-flags-standardized",
                          "without the leg flags, standardized, random 5,000",
                          dropped_dims=tuple(LEG_FLAGS), standardized=True)  # fmt: skip
            yield Variant(env, "stochastic-no-leg-flags",
                          "stochastic LunarLander without the leg flags, random 5,000",
                          data_env=stoch, dropped_dims=tuple(LEG_FLAGS))  # fmt: skip
        if env == "CartPole-v1":
            for s in EXPERT_SEEDS:
                yield Variant(env, f"expert-seed-{s}", f"PPO expert seed {s}, random 5,000",
                              expert_seed=s)  # fmt: skip
        if env in likely:
            yield Variant(env, "expert", "the expert's observation space, random 5,000",
                          observation="expert")  # fmt: skip
    # the 50,000-sample rows last (each costs tens of seconds), Table 2's own first
    for env in envs:
        yield Variant(env, "samples-50k", "all 50,000 transitions", samples=None)
        yield Variant(env, "noisy-50k", "noisy expert, all 50,000", expert="noisy", samples=None)
    for env in envs:
        yield Variant(env, "standardized-50k", "standardized states, all 50,000",
                      standardized=True, samples=None)  # fmt: skip
        if env == "LunarLander-v3":
            yield Variant(env, "stochastic-50k", "stochastic LunarLander, all 50,000",
                          data_env="ilpo/LunarLanderStochastic-v3", samples=None)  # fmt: skip
            yield Variant(env, "no-leg-flags-50k", "without the leg flags, all 50,000",
                          dropped_dims=tuple(LEG_FLAGS), samples=None)  # fmt: skip
        if env == "CartPole-v1":
            for s in EXPERT_SEEDS:
                yield Variant(env, f"expert-seed-{s}-50k", f"PPO expert seed {s}, all 50,000",
                              expert_seed=s, samples=None)  # fmt: skip
        if env in likely:
            yield Variant(env, "expert-50k", "the expert's observation space, all 50,000",
                          observation="expert", samples=None)  # fmt: skip
        if env in likely and env in PAPER_NOISY_RETURNS:
            noise = calibrated_noise(env).noise
            yield Variant(env, "noisy-paper-expert-50k",
                          f"noisy expert at noise {noise:.4g} (the paper's noisy return), the "
                          "expert's observation space, all 50,000",
                          expert="noisy", noise=noise, observation="expert",
                          samples=None)  # fmt: skip


def other_expert(env: str, seed: int, log: Callable[[str], None]) -> Path:
    """A PPO expert of another seed, trained once into the data directory (not shipped)."""
    from ilpo.experts import expert_paths
    from ilpo.experts.ppo import train_expert

    directory = dataset_cache_dir().parent / "table-variants" / "experts" / f"seed-{seed}"
    if not all(p.exists() for p in expert_paths(env, directory)):
        log(f"training the {env} PPO expert of seed {seed}")
        train_expert(ExpertTrainConfig(env=env, seed=seed, eval_episodes=20), directory, log)
    return directory


def load(v: Variant, log: Callable[[str], None]) -> Dataset:
    noise = {} if v.noise is None else {"noise": v.noise}
    config = DatasetConfig(env=v.data_env or v.env, expert=v.expert, size=SIZE, seed=0, **noise)  # type: ignore[arg-type]
    if v.expert_seed == 0:
        return get_dataset(config)[0]
    from ilpo.data.datasets import record_dataset, save_dataset

    directory = other_expert(v.env, v.expert_seed, log)
    path = directory / config.cache_name()
    if path.exists():
        return load_dataset(path, env_id=config.env)
    dataset = record_dataset(config, expert_dir=directory)
    save_dataset(dataset, path)
    return dataset


def transform(dataset: Dataset, v: Variant) -> Dataset:
    """The variant's states: first samples, dropped dimensions, per-dimension z-scores."""
    tr = dataset.transitions
    states, nxt, episodes = tr.states, tr.next_states, tr.episodes
    actions = dataset.actions
    if v.subset == "first" and v.samples is not None:
        states, nxt, episodes = states[: v.samples], nxt[: v.samples], episodes[: v.samples]
        actions = None if actions is None else actions[: v.samples]
    if v.dropped_dims:
        keep = [i for i in range(states.shape[1]) if i not in v.dropped_dims]
        states, nxt = states[:, keep], nxt[:, keep]
    if v.standardized:
        mean = states.mean(axis=0)
        std = states.std(axis=0)
        std = np.where(std > 0, std, 1.0)  # a constant dimension stays as it is
        states, nxt = (states - mean) / std, (nxt - mean) / std
    meta = dataclasses.replace(dataset.metadata, size=len(states), obs_shape=states.shape[1:])
    return Dataset(Transitions(states, nxt, episodes), meta, actions)


def analyse(v: Variant, log: Callable[[str], None]) -> TableVariant:
    t0 = time.perf_counter()
    dataset = load(v, log)
    data = transform(dataset, v)
    sub = v.samples if v.subset == "random" and v.samples is not None else None
    result = analyze_dataset(
        data,
        # k by the paper's own rule (Sec. 6.3's argmin), whatever the analysis default
        AnalysisConfig(heatmap_samples=0, pca_samples=0, max_samples=sub, seed=v.subset_seed,
                       observation=v.observation, criterion="argmin"),
    )  # fmt: skip
    t1 = result["table1"] or {}
    return TableVariant(
        env=v.env,
        variant=v.variant,
        label=v.label,
        data_env=v.data_env or v.env,
        expert=v.expert,  # type: ignore[arg-type]
        expert_seed=v.expert_seed,
        samples=int(result["dataset"]["samples"]),
        of=len(dataset),
        subset="all" if v.full else v.subset,  # type: ignore[arg-type]
        standardized=v.standardized,
        dropped_dims=list(v.dropped_dims),
        observation=v.observation,
        noise=v.noise,
        state_action=t1.get("state_action"),
        transition_action=t1.get("transition_action"),
        chosen_k=int(result["selection"]["chosen_k"]),
        min_transitions_vs_clusters=float(result["clusterability"]["min_disparity"]),
        clusterable=bool(result["clusterability"]["clusterable"]),
        expert_return=dataset.metadata.episode_return_mean,
        seconds=round(time.perf_counter() - t0, 1),
    )


def read_rows(out: Path) -> list[TableVariant]:
    path = out / "table_variants.json"
    if not path.is_file():
        return []
    return ROWS.validate_json(path.read_text())


def markdown(rows: list[TableVariant]) -> str:
    lines = [
        "# Table 1 and Table 2 under other settings",
        "",
        "Written by `experiments/table_variants.py`. Paper Table 1: state-action / "
        "transition-action disparity (deterministic expert, 5,000 states); Table 2: the latent "
        "actions ILPO-MP used.",
        "",
        "| env | variant | samples | state-action | transition-action | paper Table 1 | chosen k "
        "| paper Table 2 | min trans-clusters | expert return | s |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    f = lambda x: "-" if x is None else f"{x:.3f}"  # noqa: E731
    for r in rows:
        p1 = PAPER_TABLE1.get(r.env) if r.expert == "deterministic" else None
        p2 = PAPER_TABLE2.get((r.env, r.expert))
        lines.append(
            f"| {r.env} | {r.label} | {r.samples} of {r.of} | {f(r.state_action)} "
            f"| {f(r.transition_action)} | {'-' if p1 is None else f'{p1[0]} / {p1[1]}'} "
            f"| {r.chosen_k} | {'-' if p2 is None else p2} | {f(r.min_transitions_vs_clusters)} "
            f"| {'-' if r.expert_return is None else f'{r.expert_return:.1f}'} | {r.seconds} |"
        )
    lines += ["", "## Why they differ", ""]
    lines += [f"- **{env}**: {text}" for env, text in table_reasons(rows).items()]
    return "\n".join(lines) + "\n"


def write(out: Path, rows: list[TableVariant]) -> None:
    out.mkdir(parents=True, exist_ok=True)
    # per environment in Table 1's order, its rows in the order they are defined
    order = {(v.env, v.variant): i for i, v in enumerate(variants(list(PAPER_TABLE1)))}
    rows = sorted(rows, key=lambda r: (list(PAPER_TABLE1).index(r.env) if r.env in PAPER_TABLE1
                                       else 99, order.get((r.env, r.variant), 999)))  # fmt: skip
    (out / "table_variants.json").write_text(ROWS.dump_json(rows, indent=1).decode() + "\n")
    (out / "table_variants.md").write_text(markdown(rows))


def run(
    envs: list[str],
    out: Path = DEFAULT_OUT,
    quick: bool = False,
    log: Callable[[str], None] = lambda s: print(s, file=sys.stderr, flush=True),
) -> list[TableVariant]:
    """Measures every variant of ``envs`` not in ``out`` yet (``quick``: the 5,000-sample ones)."""
    rows = read_rows(out)
    have = {(r.env, r.variant) for r in rows}
    for v in variants(envs):
        if (v.env, v.variant) in have or (quick and v.full):
            continue
        row = analyse(v, log)
        log(
            f"{v.env} {v.variant}: {row.state_action} / {row.transition_action}, "
            f"k={row.chosen_k} ({row.seconds} s)"
        )
        rows.append(row)
        write(out, rows)  # after every row: an interrupted run resumes
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--envs", nargs="+", default=list(PAPER_TABLE1))
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT)
    parser.add_argument("--quick", action="store_true", help="only the 5,000-sample variants")
    args = parser.parse_args(argv)
    unknown = [e for e in args.envs if e not in PAPER_TABLE1]
    if unknown:
        parser.error(f"no Table 1 row for {', '.join(unknown)}")
    rows = run(args.envs, args.out, args.quick)
    write(args.out, rows)
    print(markdown(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())

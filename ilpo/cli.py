"""The ``ilpo`` command line. Flags are generated from the config models (``ilpo.config``).

Nested config fields become dotted flags: ``--latent.epochs 50``, ``--remap.steps 1000``.
``--config FILE`` (JSON or TOML, same field names, nested tables) gives base values that
flags override. Bad input ends with a one-line message and exit code 2.
"""

from __future__ import annotations

import argparse
import json
import sys
import tomllib
import typing
from collections.abc import Sequence
from pathlib import Path
from typing import Any, get_args, get_origin

from pydantic import BaseModel, ValidationError

from ilpo.config import DatasetConfig, ExpertTrainConfig, RunConfig

EXIT_USAGE = 2


class UsageError(Exception):
    """Bad input from the user: printed as one line, exit code 2."""


# ---------------------------------------------------------------- config <-> argparse


def _nested_model(annotation: Any) -> type[BaseModel] | None:
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    return None


def _choices(annotation: Any) -> list[str] | None:
    """Literal choices of a field, if it is a pure Literal."""
    if get_origin(annotation) is typing.Literal:
        return [str(a) for a in get_args(annotation)]
    return None


def _flag(path: str) -> str:
    return "--" + path.replace("_", "-")


def add_config_arguments(
    parser: argparse.ArgumentParser,
    model: type[BaseModel],
    prefix: str = "",
    skip: Sequence[str] = (),
) -> None:
    """Adds one flag per (nested) field; values stay strings until pydantic validates them."""
    for name, field in model.model_fields.items():
        if name in skip:
            continue
        path = f"{prefix}{name}"
        nested = _nested_model(field.annotation)
        if nested is not None:
            add_config_arguments(parser, nested, prefix=f"{path}.")
            continue
        default = field.default
        help_text = (field.description or "").replace("%", "%%").replace("\n", " ")
        help_text += f" (default: {default})" if default is not None else ""
        choices = _choices(field.annotation)
        parser.add_argument(
            _flag(path),
            dest=f"cfg:{path}",
            default=None,
            choices=choices,
            metavar=None if choices else name.upper(),
            help=help_text,
        )


def _set_path(target: dict[str, Any], path: str, value: Any) -> None:
    keys = path.split(".")
    for key in keys[:-1]:
        target = target.setdefault(key, {})
    target[keys[-1]] = value


def read_config_file(path: str | Path) -> dict[str, Any]:
    path = Path(path)
    if not path.is_file():
        raise UsageError(f"config file {path} does not exist")
    try:
        if path.suffix.lower() == ".toml":
            return tomllib.loads(path.read_text())
        return json.loads(path.read_text())
    except (json.JSONDecodeError, tomllib.TOMLDecodeError) as exc:
        raise UsageError(
            f"config file {path} is not valid {path.suffix[1:] or 'JSON'}: {exc}"
        ) from exc


def _merge(base: dict[str, Any], override: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for key, value in override.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _merge(out[key], value)
        else:
            out[key] = value
    return out


def format_validation_error(error: ValidationError) -> str:
    """'--latent.epochs: Input should be greater than or equal to 0'-style lines."""
    parts = []
    for err in error.errors():
        loc = ".".join(str(p) for p in err["loc"])
        message = str(err["msg"]).removeprefix("Value error, ")
        parts.append(f"{_flag(loc) if loc else 'config'}: {message}")
    return "; ".join(parts)


M = typing.TypeVar("M", bound=BaseModel)


def config_from_args(model: type[M], args: argparse.Namespace) -> M:
    """Config file values, overridden by flags, validated by the model."""
    values: dict[str, Any] = {}
    if getattr(args, "config", None):
        values = read_config_file(args.config)
    flags: dict[str, Any] = {}
    for dest, value in vars(args).items():
        if dest.startswith("cfg:") and value is not None:
            _set_path(flags, dest[4:], value)
    try:
        return model.model_validate(_merge(values, flags))
    except ValidationError as exc:
        raise UsageError(format_validation_error(exc)) from None


# ---------------------------------------------------------------- progress


class TqdmCallback:
    """One progress bar per phase, events printed above the bars."""

    def __init__(self) -> None:
        from tqdm import tqdm

        self._tqdm = tqdm
        self._bar: Any = None
        self._last = 0

    def on_phase_start(self, phase: str, total: int) -> None:
        self._bar = self._tqdm(total=total or None, desc=phase, unit="step", leave=True)
        self._last = 0

    def on_step(self, phase: str, step: int, total: int) -> bool:
        if self._bar is not None:
            self._bar.update(step - self._last)
            self._last = step
        return True

    def on_phase_end(self, phase: str) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None

    def on_event(self, kind: str, message: str) -> None:
        self._tqdm.write(f"[{kind}] {message}")


# ---------------------------------------------------------------- commands


def cmd_run(args: argparse.Namespace) -> int:
    # validated first: a bad flag is reported before seconds of importing torch
    config = config_from_args(RunConfig, args)

    from ilpo.running.pipeline import format_summary, run_pipeline
    from ilpo.summary import SUMMARY_FILE
    from ilpo.training.callbacks import Callback
    from ilpo.training.sinks import MultiSink, make_sink

    out = Path(args.out)
    callback: Any = Callback() if args.quiet else TqdmCallback()
    # beside out/metrics.jsonl, which every run writes
    sinks = MultiSink(make_sink(kind, path) for kind, path in args.sink or [])
    summary = run_pipeline(config, out, sink=sinks, callback=callback)
    print(format_summary(summary))
    print(f"wrote {out / SUMMARY_FILE} and {out / 'metrics.jsonl'}")
    for kind, path in args.sink or []:
        print(f"wrote {kind} metrics to {path}")
    return 0 if summary.status == "succeeded" else 1


def sweep_config_from_args(args: argparse.Namespace) -> Any:
    """The sweep's config file, overridden by its own flags and by the dotted run flags."""
    from ilpo.sweeps.runner import SweepConfig

    values: dict[str, Any] = read_config_file(args.config) if args.config else {}
    for name in ("name", "env", "methods", "experts", "seeds", "remaps"):
        value = getattr(args, f"sweep_{name}")
        if value is not None:
            values[name] = value
    if args.sweep_latents:
        latents = dict(values.get("latents") or {})
        for item in args.sweep_latents:
            method, sep, value = item.partition("=")
            if not sep:
                raise UsageError(f"--latents {item}: write METHOD=K, e.g. ilpo-mp=auto")
            latents[method.strip()] = value.strip() if value.strip() else None
        values["latents"] = latents
    run: dict[str, Any] = {}
    for dest, value in vars(args).items():
        if dest.startswith("cfg:") and value is not None:
            _set_path(run, dest[4:], value)
    values["run"] = _merge(values.get("run") or {}, run)
    try:
        return SweepConfig.model_validate(values)
    except ValidationError as exc:
        raise UsageError(format_validation_error(exc)) from None


def cmd_sweep(args: argparse.Namespace) -> int:
    from ilpo.sweeps.runner import SWEEP_FILE, SweepError, format_sweep, run_sweep

    config = sweep_config_from_args(args)
    if args.workers < 1:
        raise UsageError("--workers: must be at least 1")
    out = Path(args.out)
    groups = config.groups()
    print(
        f"sweep: {len(groups)} groups x {len(config.seed_list)} seeds = {config.n_members} runs"
        f" with {config.remaps} remaps each, {args.workers} worker processes -> {out}",
        flush=True,
    )

    def progress(summary: Any) -> None:
        done = sum(1 for m in summary.members if m.status == "succeeded")
        print(f"[sweep] {done}/{len(summary.members)} members succeeded", flush=True)

    try:
        summary = run_sweep(
            config, out, workers=args.workers, resume=not args.no_resume,
            on_update=None if args.quiet else progress,
        )  # fmt: skip
    except SweepError as exc:
        raise UsageError(str(exc)) from None
    print(format_sweep(summary))
    print(f"wrote {out / SWEEP_FILE}")
    return 0 if summary.status == "succeeded" else 1


def cmd_expert_train(args: argparse.Namespace) -> int:
    from ilpo.experts import ASSET_DIR
    from ilpo.experts.ppo import train_expert

    config = config_from_args(ExpertTrainConfig, args)
    directory = Path(args.out) if args.out else ASSET_DIR
    meta = train_expert(config, directory=directory)
    print(json.dumps(meta.get("deterministic_return"), indent=None))
    return 0


def cmd_expert_eval(args: argparse.Namespace) -> int:
    from ilpo.environments.registry import check_env_id
    from ilpo.experts.policy import evaluate_expert

    check_env_id(args.env)
    for kind in ("deterministic", "noisy"):
        mean, std = evaluate_expert(args.env, episodes=args.episodes, kind=kind, noise=args.noise)
        label = kind if kind == "deterministic" else f"noisy ({args.noise:g})"
        print(f"{args.env} {label}: {mean:.1f} +- {std:.1f} over {args.episodes} episodes")
    return 0


def cmd_expert_calibrate(args: argparse.Namespace) -> int:
    from ilpo.experts.references import SHIPPED_CALIBRATIONS, calibrated_noise, check_paper_noise

    try:
        check_paper_noise(args.env)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    root = SHIPPED_CALIBRATIONS.parent if args.ship else None
    cal = calibrated_noise(args.env, episodes=args.episodes, seed=args.seed, root=root)
    for noise, mean in cal.steps:
        print(f"  noise {noise:.4f}: {mean:.1f}")
    print(
        f"{args.env}: noise {cal.noise:.4f} scores {cal.mean:.1f} +- {cal.ci95:.1f} (95 %) over "
        f"{cal.episodes} episodes; the paper's noisy expert {cal.target:g}"
    )
    return 0


def cmd_expert_references(args: argparse.Namespace) -> int:
    from ilpo.environments.registry import check_env_id
    from ilpo.experts.references import reference

    check_env_id(args.env)
    for policy in ("deterministic", "noisy", "random"):
        ref = reference(args.env, policy, noise=args.noise, episodes=args.episodes)
        label = f"noisy ({ref.noise:g})" if policy == "noisy" else policy
        print(
            f"{args.env} {label}: {ref.mean:.1f} +- {ref.ci95:.1f} (95 %, {ref.episodes} episodes)"
        )
    return 0


def cmd_expert_list(args: argparse.Namespace) -> int:
    from ilpo.experts import shipped_experts

    for meta in shipped_experts():
        ret = meta.get("deterministic_return", {})
        print(f"{meta['env_id']:<28} PPO {meta['timesteps']:>9} steps  return {ret.get('mean')}")
    return 0


def cmd_dataset_record(args: argparse.Namespace) -> int:
    from ilpo.data.datasets import record_dataset, save_dataset

    config = config_from_args(DatasetConfig, args)
    dataset = record_dataset(config)
    path = save_dataset(dataset, Path(args.out))
    meta = dataset.metadata
    print(
        f"wrote {path}: {meta.size} transitions in {meta.n_episodes} episodes, "
        f"mean episode return {meta.episode_return_mean}"
    )
    return 0


def cmd_dataset_list(args: argparse.Namespace) -> int:
    from ilpo.data.datasets import dataset_cache_dir, list_cached

    rows = list_cached()
    if not rows:
        print(f"no cached datasets in {dataset_cache_dir()}")
    for meta in rows:
        if "error" in meta:
            print(f"{meta['path']}: unreadable ({meta['error']})")
            continue
        print(
            f"{meta.get('env_id')!s:<28} {meta.get('expert')!s:<13} n={meta.get('size'):<7} "
            f"seed={meta.get('seed')} return={meta.get('episode_return_mean')}  {meta['path']}"
        )
    return 0


def cmd_dataset_info(args: argparse.Namespace) -> int:
    from dataclasses import asdict

    from ilpo.data.datasets import load_dataset

    dataset = load_dataset(args.file)
    print(json.dumps(asdict(dataset.metadata), indent=2, default=str))
    return 0


def cmd_dataset_import_minari(args: argparse.Namespace) -> int:
    from ilpo.data.datasets import save_dataset
    from ilpo.data.minari import import_minari

    dataset = import_minari(args.source, Path(args.root) if args.root else None)
    path = save_dataset(dataset, Path(args.out))
    meta = dataset.metadata
    print(
        f"wrote {path}: {meta.size} transitions in {meta.n_episodes} episodes from "
        f"{meta.origin} (env {meta.env_id}, {meta.n_actions} actions, kept for diagnostics only)"
    )
    return 0


def cmd_dataset_export_minari(args: argparse.Namespace) -> int:
    from ilpo.data.datasets import load_dataset
    from ilpo.data.minari import export_minari

    dataset = load_dataset(args.file)
    path = export_minari(dataset, args.id, Path(args.root) if args.root else None)
    print(f"wrote Minari dataset {args.id} ({dataset.metadata.n_episodes} episodes) to {path}")
    return 0


def cmd_envs(args: argparse.Namespace) -> int:
    from ilpo.environments.registry import paper_env_infos

    for info in paper_env_infos():
        print(
            f"{info.env_id:<32} actions={info.n_actions} obs={info.obs_shape}  {info.description}"
        )
    return 0


def cmd_analyze(args: argparse.Namespace) -> int:
    from ilpo.diagnostics.selection import AnalysisConfig, format_report, run_analysis

    config = config_from_args(AnalysisConfig, args)
    if args.all_settings:  # Table 1/2 under every observation space and prior features
        from ilpo.data.datasets import load_dataset
        from ilpo.diagnostics.selection import format_settings_table, settings_table

        print(format_settings_table(settings_table(load_dataset(args.dataset), config)))
        return 0
    result = run_analysis(args.dataset, args.out, config)
    print(format_report(result))
    return 0


def cmd_choose_k(args: argparse.Namespace) -> int:
    from ilpo.diagnostics.kempirical import EmpiricalKConfig, empirical_choice
    from ilpo.diagnostics.selection import format_evidence
    from ilpo.sweeps.runner import SweepError, format_sweep

    config = config_from_args(EmpiricalKConfig, args)
    print(
        f"choose-k: ILPO-MP with k in {config.candidates}, {config.seeds} seed(s) x "
        f"{config.remaps} remap(s) each; this trains and acts in {config.env} -> {args.out}",
        flush=True,
    )
    try:
        choice, summary = empirical_choice(config, args.out)
    except SweepError as exc:
        raise UsageError(str(exc)) from None
    print(format_sweep(summary))
    print("\n".join(format_evidence(None, choice.model_dump())))
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="ilpo",
        description="ILPO Studio: imitation learning from observations with latent policies.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    run = sub.add_parser(
        "run", help="expert data -> (pre-training) -> latent policy -> remap -> eval"
    )
    run.add_argument("--config", help="JSON or TOML file with RunConfig fields")
    run.add_argument("--out", required=True, help="output directory")
    run.add_argument("--quiet", action="store_true", help="no progress bars")
    run.add_argument(
        "--sink", nargs=2, action="append", metavar=("KIND", "PATH"),
        help="also write every metric point to PATH: jsonl or csv (a file), tensorboard (a "
        "directory of event files); repeatable",
    )  # fmt: skip
    add_config_arguments(run, RunConfig)
    run.set_defaults(func=cmd_run)

    sweep = sub.add_parser(
        "sweep", help="the paper's protocol: methods x experts x seeds, aggregated (Sec. 5)"
    )
    sweep.add_argument("--config", help="JSON or TOML file with SweepConfig fields")
    sweep.add_argument("--out", required=True, help="output directory (resumed if it exists)")
    sweep.add_argument("--name", dest="sweep_name", help="display name")
    sweep.add_argument("--env", dest="sweep_env", help="environment id (default: CartPole-v1)")
    sweep.add_argument(
        "--methods", dest="sweep_methods", nargs="*", metavar="METHOD",
        help="ilpo, ilpo-mp, guided (default: ilpo ilpo-mp)",
    )  # fmt: skip
    sweep.add_argument(
        "--experts", dest="sweep_experts", nargs="*", metavar="KIND",
        help="deterministic, noisy or noisy:<noise> (default: deterministic noisy)",
    )  # fmt: skip
    sweep.add_argument(
        "--seeds", dest="sweep_seeds", metavar="N|LIST",
        help="a count (seeds 0..N-1, paper: 12) or a comma-separated list (default: 12)",
    )  # fmt: skip
    sweep.add_argument(
        "--remaps", dest="sweep_remaps", metavar="N",
        help="remappings per latent policy (paper: 25, the default)",
    )  # fmt: skip
    sweep.add_argument(
        "--latents", dest="sweep_latents", nargs="+", metavar="METHOD=K",
        help="|Z| per method: an integer, auto, paper (Table 2's), or empty for the number of "
        "actions (default: ilpo=<actions>, ilpo-mp=auto, guided=auto)",
    )  # fmt: skip
    sweep.add_argument(
        "--workers", type=int, default=2, help="worker processes, each taking whole groups"
    )
    sweep.add_argument(
        "--no-resume", action="store_true", help="run every member again, finished or not"
    )
    sweep.add_argument("--quiet", action="store_true", help="no progress lines")
    # The dotted overrides of `ilpo run` (the sweep sets env, method, expert, seed, latents).
    add_config_arguments(
        sweep, RunConfig, skip=("env", "method", "expert", "noise", "seed", "latents")
    )
    sweep.set_defaults(func=cmd_sweep)

    expert = sub.add_parser("expert", help="PPO experts").add_subparsers(
        dest="expert_command", required=True, metavar="ACTION"
    )
    train = expert.add_parser("train", help="train a PPO expert (RL Zoo hyperparameters)")
    train.add_argument("--out", help="directory for the expert files (default: the shipped ones)")
    train.add_argument("--config", help="JSON or TOML file with the fields below")
    add_config_arguments(train, ExpertTrainConfig)
    train.set_defaults(func=cmd_expert_train)
    ev = expert.add_parser("eval", help="deterministic and noisy return of a shipped expert")
    ev.add_argument("--env", required=True)
    ev.add_argument("--episodes", type=int, default=20)
    ev.add_argument("--noise", type=float, default=0.2)
    ev.set_defaults(func=cmd_expert_eval)
    cal = expert.add_parser(
        "calibrate", help="the noise at which the expert scores the paper's noisy return"
    )
    cal.add_argument("--env", required=True)
    cal.add_argument("--episodes", type=int, default=100)
    cal.add_argument("--seed", type=int, default=40_000)
    cal.add_argument("--ship", action="store_true", help="write it to the shipped calibrations")
    cal.set_defaults(func=cmd_expert_calibrate)
    refs = expert.add_parser(
        "references", help="expert, noisy expert and random returns with 95 %% intervals (cached)"
    )
    refs.add_argument("--env", required=True)
    refs.add_argument("--episodes", type=int, default=100)
    refs.add_argument("--noise", type=float, default=0.2)
    refs.set_defaults(func=cmd_expert_references)
    expert.add_parser("list", help="shipped experts").set_defaults(func=cmd_expert_list)

    dataset = sub.add_parser("dataset", help="state-only datasets").add_subparsers(
        dest="dataset_command", required=True, metavar="ACTION"
    )
    record = dataset.add_parser("record", help="record (s, s') pairs from a shipped expert")
    record.add_argument("--out", required=True, help="output .npz file")
    record.add_argument("--config", help="JSON or TOML file with the fields below")
    add_config_arguments(record, DatasetConfig)
    record.set_defaults(func=cmd_dataset_record)
    dataset.add_parser("list", help="datasets cached in ILPO_DATA_DIR").set_defaults(
        func=cmd_dataset_list
    )
    info = dataset.add_parser("info", help="validate a dataset file and print its metadata")
    info.add_argument("file")
    info.set_defaults(func=cmd_dataset_info)
    root_help = "Minari's datasets directory (default: MINARI_DATASETS_PATH or ~/.minari/datasets)"
    imp = dataset.add_parser(
        "import-minari", help="convert a local Minari dataset (discrete actions) to our format"
    )
    imp.add_argument("source", metavar="DATASET_ID_OR_PATH")
    imp.add_argument("--out", required=True, help="output .npz file")
    imp.add_argument("--root", help=root_help)
    imp.set_defaults(func=cmd_dataset_import_minari)
    exp = dataset.add_parser("export-minari", help="write one of our datasets as a Minari dataset")
    exp.add_argument("file", help="our .npz dataset")
    exp.add_argument("--id", required=True, help="Minari dataset id, e.g. ilpo/cartpole-expert-v0")
    exp.add_argument("--root", help=root_help)
    exp.set_defaults(func=cmd_dataset_export_minari)

    sub.add_parser("envs", help="environments the studio can train").set_defaults(func=cmd_envs)

    analyze = sub.add_parser(
        "analyze", help="Procrustes disparities, cluster-count selection (Table 1, Fig. 7)"
    )
    analyze.add_argument("dataset", help="dataset .npz file")
    analyze.add_argument("--out", required=True, help="output directory")
    analyze.add_argument("--config", help="JSON or TOML file with the fields below")
    analyze.add_argument(
        "--all-settings", action="store_true",
        help="print Table 1 and the chosen k under every observation space and prior features "
        "(no files are written)",
    )  # fmt: skip
    try:
        from ilpo.diagnostics.selection import AnalysisConfig

        add_config_arguments(analyze, AnalysisConfig)
    except ImportError:  # pragma: no cover - the analysis module is part of the package
        pass
    analyze.set_defaults(func=cmd_analyze)

    choose = sub.add_parser(
        "choose-k",
        help="pick |Z| by a short ILPO-MP sweep scored by the return (acts in the environment, "
        "unlike `ilpo analyze`)",
    )
    choose.add_argument("--out", required=True, help="output directory of the sweep (resumed)")
    choose.add_argument("--config", help="JSON or TOML file with the fields below")
    from ilpo.diagnostics.kempirical import EmpiricalKConfig

    add_config_arguments(choose, EmpiricalKConfig)
    choose.set_defaults(func=cmd_choose_k)
    return parser


def main(argv: list[str] | None = None, parser: argparse.ArgumentParser | None = None) -> int:
    from ilpo.data.datasets import DatasetError

    parser = parser or build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except (UsageError, DatasetError, ValueError, FileNotFoundError) as exc:
        print(f"ilpo: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("ilpo: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

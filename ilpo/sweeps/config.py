"""A sweep's config and its expansion into groups (Sec. 5, Figs. 5, 8).

This module owns ``SweepConfig`` (an environment, methods, expert kinds with their noise, seeds,
remaps per latent policy and the run-config overrides they share), ``ExpertSpec`` and the
*groups* a sweep expands into, one per (method, expert, |Z|): a ``RunConfig`` and the seeds that
run it (``ilpo.running.group.run_group`` trains a group at once).
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Annotated, Any, get_args

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    WithJsonSchema,
    field_validator,
    model_validator,
)

from ilpo.config import (
    MODE_PRIOR_METHODS,
    NOT_BOOL,
    ExpertKind,
    FrozenConfig,
    Int,
    Latents,
    Method,
    RunConfig,
)
from ilpo.patterns import comma_list, decimal_upto, items

DEFAULT_LATENTS: dict[Method, Latents] = {"ilpo": None, "ilpo-mp": "auto", "guided": "auto"}
"""|Z| per method as in the paper: the number of actions for ILPO, the selected k otherwise."""

OWNED_FIELDS = ("env", "method", "expert", "noise", "seed", "latents")
"""RunConfig fields the sweep sets itself (not allowed in its ``run`` overrides)."""

DEFAULT_NOISE = 0.2
DEFAULT_METHODS: tuple[Method, ...] = ("ilpo", "ilpo-mp")
"""The methods a sweep compares unless told otherwise."""

MAX_GROUPS = 1_000
"""Most (method, expert, |Z|) groups of one sweep (the paper's protocol has a few dozen)."""
MAX_MEMBERS = 20_000
"""Most member runs of one sweep (groups x seeds)."""
MAX_SEEDS = 1000
"""Most seeds of a sweep given as a count."""
SEED_MAX = 2**31 - 1

SEEDS_COUNT_TEXT = f"^ *0*{decimal_upto(MAX_SEEDS)} *$"  # int() reads leading zeros
SEEDS_LIST_TEXT = comma_list(decimal_upto(SEED_MAX, low=0), least=2)
"""``seeds`` as text (the CLI's and the form's words): a count, or two or more seeds."""
SEEDS_SCHEMA = {
    "anyOf": [
        {"type": "integer", "minimum": 1, "maximum": MAX_SEEDS},
        {
            "type": "array",
            "items": {"type": "integer", "minimum": 0, "maximum": SEED_MAX},
            "minItems": 1,
            "uniqueItems": True,
        },
        {"type": "string", "pattern": SEEDS_COUNT_TEXT},
        {"type": "string", "pattern": SEEDS_LIST_TEXT},
    ]
}
"""What ``SweepConfig.seeds`` accepts (its validators say why a value is refused)."""


def _methods_named(schema: dict[str, Any]) -> None:
    """``latents`` names only methods of the sweep (``methods``, default DEFAULT_METHODS)."""
    rules = []
    for method in get_args(Method):
        then: dict[str, Any] = {"properties": {"methods": {"contains": {"const": method}}}}
        if method not in DEFAULT_METHODS:
            then["required"] = ["methods"]
        latents = {"properties": {"latents": {"required": [method]}}, "required": ["latents"]}
        rules.append({"if": latents, "then": then})
    schema["allOf"] = rules


# ----------------------------------------------------------------------------- config


class ExpertSpec(FrozenConfig):
    """One kind of demonstrations: the expert's mode, or the noisy expert with its noise."""

    kind: ExpertKind
    """deterministic: the mode of the shipped expert's policy; noisy: a uniform random action
    with probability ``noise``."""
    noise: Annotated[float, Field(ge=0, le=1), NOT_BOOL] = DEFAULT_NOISE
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

    model_config = ConfigDict(json_schema_extra=_methods_named)

    name: Annotated[str, Field(max_length=200)] | None = None
    """Display name."""
    env: str = "CartPole-v1"
    """Gymnasium environment id of every member."""
    methods: Annotated[
        list[Method], Field(min_length=1, json_schema_extra={"uniqueItems": True})
    ] = Field(default_factory=lambda: list(DEFAULT_METHODS))
    """Methods to compare (ilpo, ilpo-mp, guided)."""
    experts: Annotated[list[ExpertSpec], Field(min_length=1)] = Field(
        default_factory=lambda: [ExpertSpec(kind="deterministic"), ExpertSpec(kind="noisy")]
    )
    """Expert kinds of the demonstrations: 'deterministic', 'noisy' or 'noisy:<noise>'."""
    seeds: Annotated[Int | list[Int], WithJsonSchema(SEEDS_SCHEMA)] = 12
    """A count (seeds 0 .. n-1; the paper ran 12) or an explicit list of training seeds."""
    remaps: Annotated[int, Field(ge=1, le=100), NOT_BOOL] = 25
    """Independent remappings per latent policy (``remap.repeats``; the paper ran 25)."""
    latents: dict[Method, Latents | Annotated[list[Latents], Field(min_length=1)]] = Field(
        default_factory=dict, json_schema_extra={"propertyNames": {"enum": list(get_args(Method))}}
    )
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
            if re.fullmatch(SEEDS_LIST_TEXT, value):
                return [int(seed) for seed in items(value)]
            if value.strip(" ").isascii() and value.strip(" ").isdigit():
                return int(value)  # its range is checked as a number's
            raise ValueError("a count or a comma-separated list of seeds")
        return value

    @field_validator("seeds")
    @classmethod
    def _unique_seeds(cls, value: int | list[int]) -> int | list[int]:
        if isinstance(value, int) and not 1 <= value <= MAX_SEEDS:
            raise ValueError(f"the number of seeds must be between 1 and {MAX_SEEDS}")
        if isinstance(value, list):
            if any(not 0 <= s <= SEED_MAX for s in value):
                raise ValueError("a seed must be between 0 and 2**31 - 1")
            if not value:
                raise ValueError("the list of seeds is empty")
            if len(set(value)) != len(value):
                raise ValueError("a seed is listed twice")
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
        # Counted before anything is expanded: a few KiB of lists must not build millions.
        if self.n_groups > MAX_GROUPS or self.n_members > MAX_MEMBERS:
            raise ValueError(
                f"the sweep has {self.n_groups} groups and {self.n_members} members: at most "
                f"{MAX_GROUPS} groups and {MAX_MEMBERS} members"
            )
        # Every group's RunConfig must validate: bad overrides fail here, not in a worker.
        self.groups()
        return self

    # ------------------------------------------------------------------ expansion

    @property
    def seed_list(self) -> list[int]:
        return list(range(self.seeds)) if isinstance(self.seeds, int) else list(self.seeds)

    def latents_of(self, method: Method) -> list[Latents]:
        value = self.latents.get(method, DEFAULT_LATENTS[method])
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
    def n_groups(self) -> int:
        """Groups of the expansion, counted without expanding."""
        return len(self.experts) * sum(len(self.latents_of(m)) for m in self.methods)

    @property
    def n_members(self) -> int:
        """Member runs of the expansion, counted without expanding."""
        seeds = self.seeds if isinstance(self.seeds, int) else len(self.seeds)
        return self.n_groups * seeds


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

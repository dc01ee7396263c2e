"""Typed, frozen configuration: one model per phase, one source of truth.

The CLI flags (``ilpo.cli``), the REST schema of the service and the stored run record are all
generated from these models, so a default changes in exactly one place. Each field's docstring
is its help text (``use_attribute_docstrings``). Defaults follow the ILPO-MP paper (A.1) and
the original ILPO (Edwards et al. 2019).
"""

from __future__ import annotations

import re
from typing import Annotated, Any, Literal

from pydantic import (
    AfterValidator,
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    WithJsonSchema,
    field_validator,
    model_validator,
)

from ilpo.environments.observation import ObservationSpace
from ilpo.experts import ExpertKind
from ilpo.paper.tables import paper_latents, paper_latents_envs
from ilpo.patterns import BLANK, NOT_BLANK, any_case

Method = Literal["ilpo", "ilpo-mp", "guided"]
CollapseSignal = Literal[
    "perplexity",
    "dead_latents",
    "mutual_information",
    "mode_separation",
    "choice_winner_gap",
    "probe_nmi",
]
"""Window signals of ``ilpo.diagnostics.signals`` that a collapse rule can watch."""

PriorFeatures = Literal["raw", "standardized", "no-binary"]
"""What the mode prior clusters (``ilpo.priors.prior_features``)."""
RemapProtocol = Literal["separate-eval", "original"]
"""How remapping evaluates (``ilpo.remapping.single``)."""

#: Methods that need the clustering mode prior (Sec. 4.2, 4.3).
MODE_PRIOR_METHODS: frozenset[str] = frozenset({"ilpo-mp", "guided"})


def _not_bool(value: Any) -> Any:
    # pydantic's lax mode reads true as 1: JSON has booleans, and none of them is a number
    if isinstance(value, bool):
        raise ValueError("a boolean is not a number")
    return value


NOT_BOOL = BeforeValidator(_not_bool)
"""A number field's last annotation (after its ``Field`` constraints, which pydantic then
still writes as JSON Schema's minimum/maximum): a JSON number or a decimal string, as CLI
flags and form fields give it, never a boolean."""
Int = Annotated[int, NOT_BOOL]
Float = Annotated[float, NOT_BOOL]

LATENTS_MIN, LATENTS_MAX = 2, 256
"""|Z| of a run: one latent action cannot be remapped; 256 is the largest codebook trained."""


_LATENTS_NUMBER = "0*(?:[2-9]|[1-9][0-9]|1[0-9]{2}|2[0-4][0-9]|25[0-6])"
"""LATENTS_MIN .. LATENTS_MAX in decimal (leading zeros allowed, as int() reads them)."""
LATENTS_TEXT = (
    f"^ *(?:{'|'.join(any_case(w) for w in ('none', 'default', 'auto', 'paper'))}"
    f"|{_LATENTS_NUMBER})? *$"
)
"""|Z| as text (CLI flags, form fields): empty, none or default (the number of actions), auto,
paper (any case) or a number."""


def _parse_latents(value: Any) -> Any:
    if not isinstance(value, str):
        return value
    text = value.strip(" ").lower()
    if text.isascii() and text.isdigit():
        return int(text)  # its range is checked as a number's
    if re.fullmatch(LATENTS_TEXT, value) is None:
        raise ValueError("must be an integer >= 2, 'auto', 'paper' or empty")
    return None if text in ("", "none", "default") else text


def _latents_range(value: int | str | None) -> int | str | None:
    if isinstance(value, int) and not LATENTS_MIN <= value <= LATENTS_MAX:
        raise ValueError(
            f"|Z| must be between {LATENTS_MIN} and {LATENTS_MAX}: one latent action cannot be "
            "remapped"
        )
    return value


Latents = Annotated[
    Int | Literal["auto", "paper"] | None,
    BeforeValidator(_parse_latents),
    AfterValidator(_latents_range),
    WithJsonSchema(
        {
            "anyOf": [
                {"type": "integer", "minimum": LATENTS_MIN, "maximum": LATENTS_MAX},
                {"type": "string", "enum": ["auto", "paper"]},
                {"type": "null"},
                {"type": "string", "pattern": LATENTS_TEXT},
            ]
        }
    ),
]
"""|Z|: an integer >= 2, 'auto' (Sec. 6.3's selected k), 'paper' (Table 2's k for the
environment and expert) or None (the number of actions); as text: ``LATENTS_TEXT``."""


class FrozenConfig(BaseModel):
    """Base: immutable, unknown keys rejected, field docstrings become descriptions; NaN and
    infinities refused (JSON has neither, and no budget or rate is meant to be one)."""

    model_config = ConfigDict(
        frozen=True, extra="forbid", use_attribute_docstrings=True, allow_inf_nan=False
    )


class OptimizerConfig(FrozenConfig):
    """Adam settings shared by the two latent phases (Edwards et al.: lr 2e-4, beta1 0.5)."""

    epochs: Annotated[int, Field(ge=0, le=10_000), NOT_BOOL] = 50
    """Passes over the dataset."""
    batch_size: Annotated[int, Field(ge=1, le=65_536), NOT_BOOL] = 32
    """Transitions per gradient step."""
    lr: Annotated[float, Field(gt=0, le=1.0), NOT_BOOL] = 2e-4
    """Adam learning rate."""
    beta1: Annotated[float, Field(ge=0, lt=1.0), NOT_BOOL] = 0.5
    """Adam beta1."""


class PretrainConfig(OptimizerConfig):
    """ILPO-MP pre-training on cluster pseudo-labels (Algorithm 1, Eq. 9)."""

    epochs: Annotated[int, Field(ge=0, le=10_000), NOT_BOOL] = 20
    """Pre-training passes over the dataset (paper: 20 for the vector tasks, 30 for Pong)."""


class LatentConfig(OptimizerConfig):
    """Latent policy learning (Eqs. 5, 6; guided: Eq. 10)."""

    epochs: Annotated[int, Field(ge=1, le=10_000), NOT_BOOL] = 50
    """Latent policy learning passes over the dataset (ILPO-MP paper: 50, original ILPO: 100).
    At least 1: without latent learning there is no policy to remap or collapse to judge."""


class RemapConfig(FrozenConfig):
    """Action remapping with environment interaction (Edwards et al., Sec. 3.2)."""

    steps: Annotated[int, Field(ge=0, le=10_000_000), NOT_BOOL] = 1000
    """Environment steps of the remapping budget."""
    epsilon: Annotated[float, Field(ge=0, le=1), NOT_BOOL] = 0.2
    """Constant epsilon of the epsilon-greedy exploration."""
    lr: Annotated[float, Field(gt=0, le=1.0), NOT_BOOL] = 2e-3
    """Adam learning rate of the action remapping network."""
    batch_size: Annotated[int, Field(ge=1, le=65_536), NOT_BOOL] = 32
    """Replay batch per environment step (training starts once this many samples exist)."""
    replay_size: Annotated[int, Field(ge=1, le=10_000_000), NOT_BOOL] = 50_000
    """Capacity of the (s, a, z*) replay buffer."""
    eval_every: Annotated[int, Field(ge=1, le=10_000_000), NOT_BOOL] = 50
    """A greedy evaluation episode every this many environment steps (not counted in the budget)."""
    final_episodes: Annotated[int, Field(ge=1, le=10_000), NOT_BOOL] = 10
    """Greedy episodes after the budget whose mean return is the run's final return."""
    repeats: Annotated[int, Field(ge=1, le=100), NOT_BOOL] = 1
    """Independent remapping runs of the one latent policy, each with a fresh ARN (the paper
    ran 25 per latent policy); the final return is the mean over all of them."""
    protocol: RemapProtocol = "separate-eval"
    """separate-eval: evaluate in an environment of its own, reset the training one at episode
    ends; original: as the original ILPO's code, evaluate and then restart the training
    environment, so the ARN learns from segments of at most eval_every steps."""

    arn_width: Annotated[int, Field(ge=8, le=1024), NOT_BOOL] = 128
    """Hidden width of the vector ARN's own state encoder (its code is twice as wide)."""
    arn_encoder_layers: Annotated[int, Field(ge=1, le=4), NOT_BOOL] = 1
    """Hidden layers of the vector ARN's state encoder before its code layer."""
    arn_hidden: tuple[Annotated[int, Field(ge=1, le=1024), NOT_BOOL], ...] = (64, 32)
    """Widths of the vector ARN's layers on [code, embed(z)] before its action logits
    (the original ILPO: 64, 32); the compiled loops implement two such layers."""

    @field_validator("arn_hidden", mode="before")
    @classmethod
    def _split_arn_hidden(cls, value: Any) -> Any:
        return _split_widths(value)

    @field_validator("arn_hidden")
    @classmethod
    def _some_layers(cls, value: tuple[int, ...]) -> tuple[int, ...]:
        if not 1 <= len(value) <= 4:
            raise ValueError("give 1 to 4 hidden widths")
        return value


def _split_widths(value: Any) -> Any:
    # CLI flags and form fields give "64,32"
    if isinstance(value, str):
        return tuple(int(part) for part in value.split(",") if part.strip())
    return value


class NetworkConfig(FrozenConfig):
    """Shape of the vector latent model (Edwards et al.'s ILPO: width 128, one hidden layer in
    the encoder and in the generator). The compiled loops (``ilpo.native``) implement one
    hidden layer each, of any width; other shapes train in torch. The fields are
    ``ilpo.networks.vector.LatentModel``'s keyword arguments."""

    width: Annotated[int, Field(ge=8, le=1024), NOT_BOOL] = 128
    """Hidden width of the encoder and the generator; the state code is twice as wide."""
    encoder_layers: Annotated[int, Field(ge=1, le=4), NOT_BOOL] = 1
    """Hidden layers of the state encoder before its code layer."""
    generator_layers: Annotated[int, Field(ge=1, le=4), NOT_BOOL] = 1
    """Hidden layers of the latent dynamics G after the layer on [code, embed(z)]."""


COLLAPSE_STEPS_MAX = 10**9
"""Bound of the detector's step counts: far beyond any run, well inside 64 bits."""


class CollapseConfig(FrozenConfig):
    """Mode-collapse detector on the unique latent actions per batch (paper Fig. 1b)."""

    threshold: Annotated[int, Field(ge=1, le=4096), NOT_BOOL] = 1  # |Z| is at most 4096
    """A batch counts as collapsed when the latent policy picks at most this many latents."""
    window: Annotated[int, Field(ge=1, le=COLLAPSE_STEPS_MAX), NOT_BOOL] = 500
    """Consecutive collapsed batches after which the run is flagged."""
    on_collapse: Literal["continue", "stop"] = "continue"
    """What a flagged collapse does to the run: continue training, or stop it early."""
    signals: tuple[CollapseSignal, ...] = (
        "perplexity",
        "dead_latents",
        "mutual_information",
        "mode_separation",
    )
    """Window signals that vote for a collapse besides the unique latents (docs/diagnostics.md)."""
    quorum: Annotated[int, Field(ge=0, le=6), NOT_BOOL] = 2
    """Voting signals flagged together that make a collapse (0: the unique latents alone)."""
    patience: Annotated[int, Field(ge=1, le=100_000), NOT_BOOL] = 5
    """Consecutive logging windows a signal must meet its rule before it is flagged."""
    warmup: Annotated[int, Field(ge=0, le=COLLAPSE_STEPS_MAX), NOT_BOOL] = 200
    """Latent steps before the window signals may flag (the policy starts uniform)."""
    effective_latents_below: Annotated[float, Field(ge=1, le=4096), NOT_BOOL] = 1.5
    """The perplexity signal flags when the effective number of latents in use, exp(H) (the
    normalized perplexity exp(H)/|Z| times |Z|), is at or below this: 1 is one latent."""
    dead_after: Annotated[int, Field(ge=1, le=COLLAPSE_STEPS_MAX), NOT_BOOL] = 100
    """Steps without being chosen after which a latent counts as dead; flagged when at most
    ``threshold`` latents are alive."""
    mi_below: Annotated[float, Field(ge=0, le=1), NOT_BOOL] = 0.05
    """Mutual-information proxy, as a fraction of log |Z|, at or below which pi is flagged."""
    separation_below: Annotated[float, Field(ge=0, le=1000), NOT_BOOL] = 0.05
    """Generator mode separation (pairwise delta distance / mean |delta|) flagged at or below."""
    gap_above: Annotated[float, Field(ge=0, le=1), NOT_BOOL] = 0.5
    """Total variation between choices and Eq. 5 min-winners flagged at or above (a warning)."""
    probe_nmi_below: Annotated[float, Field(ge=0, le=1), NOT_BOOL] = 0.05
    """Ground-truth probe NMI flagged at or below (diverse but useless latents)."""
    probe_size: Annotated[int, Field(ge=0, le=100_000), NOT_BOOL] = 256
    """States of the fixed slice the ground-truth probe scores (0: no probe); diagnostics only."""
    probe_every: Annotated[int, Field(ge=1, le=COLLAPSE_STEPS_MAX), NOT_BOOL] = 100
    """Latent steps between two probe scores (at the logging window that reaches them)."""

    @field_validator("signals", mode="before")
    @classmethod
    def _split_signals(cls, value: Any) -> Any:
        # CLI flags and form fields give "a,b,c"
        if isinstance(value, str):
            return tuple(part.strip() for part in value.split(",") if part.strip())
        return value


class DatasetConfig(FrozenConfig):
    """Recording a state-only dataset from a shipped expert (paper A.1)."""

    env: str = "CartPole-v1"
    """Gymnasium environment id (discrete actions)."""
    expert: ExpertKind = "deterministic"
    """deterministic: the mode of the expert policy; noisy: a uniform random action with
    probability ``noise``."""
    noise: Annotated[float, Field(ge=0, le=1), NOT_BOOL] = 0.2
    """Probability of a uniform random action for the noisy expert."""
    size: Annotated[int, Field(ge=1, le=10_000_000), NOT_BOOL] = 50_000
    """Number of (s, s') transitions."""
    seed: Annotated[int, Field(ge=0, le=2**31 - 1), NOT_BOOL] = 0
    """Seed of the recording episodes and of the action noise."""

    @field_validator("env")
    @classmethod
    def _known_env(cls, value: str) -> str:
        from ilpo.environments.registry import check_env_id

        check_env_id(value, pixels=False)  # recordings are vector; pixel data is rendered
        return value

    def cache_name(self) -> str:
        """File name of this dataset in the data directory's cache."""
        noise = f"-noise{self.noise:g}" if self.expert == "noisy" else ""
        safe_env = self.env.replace("/", "_")
        return f"{safe_env}-{self.expert}{noise}-n{self.size}-seed{self.seed}.npz"


def _run_rules(schema: dict[str, Any]) -> None:
    """``RunConfig``'s rules between fields (its model validators), as JSON Schema ``if`` /
    ``then``, built from the tables those validators read: a client, the form and the API's
    fuzzer see them in the OpenAPI document too. ``env`` itself is any registered
    environment with discrete actions (decided at run time); the rules name the ones they
    allow or refuse."""
    from ilpo.environments.registry import PAPER_ENVS, PIXEL_ENVS
    from ilpo.experts.normalization import expert_statistics
    from ilpo.experts.references import PAPER_NOISY_RETURNS

    default_env = schema["properties"]["env"].get("default")

    def when(field: str, value: dict[str, Any], then: dict[str, Any]) -> dict[str, Any]:
        return {"if": {"properties": {field: value}, "required": [field]}, "then": then}

    def env_in(envs: list[str]) -> dict[str, Any]:
        rule: dict[str, Any] = {"properties": {"env": {"enum": sorted(envs)}}}
        if default_env not in envs:
            rule["required"] = ["env"]
        return rule

    not_pixels = {"properties": {"env": {"not": {"enum": sorted(PIXEL_ENVS)}}}}
    paper_text = {"type": "string", "pattern": f"^ *{any_case('paper')} *$"}
    paper = {"anyOf": [{"const": "paper"}, paper_text]}
    schema["allOf"] = [
        when("noise", {"const": "paper"}, env_in(list(PAPER_NOISY_RETURNS))),
        when(
            "observation",
            {"const": "expert"},
            env_in([e for e in PAPER_ENVS if expert_statistics(e) is not None]),
        ),
        when("observation", {"const": "standardized"}, not_pixels),
        when("prior_features", {"enum": ["standardized", "no-binary"]}, not_pixels),
        when("latents", paper, env_in(paper_latents_envs())),
    ]


class RunConfig(FrozenConfig):
    """A whole ILPO / ILPO-MP / guided ILPO-MP run: data, training, remapping, evaluation."""

    model_config = ConfigDict(json_schema_extra=_run_rules)

    env: str = "CartPole-v1"
    """Gymnasium environment id (discrete actions); remapping and evaluation act in it."""
    method: Method = "ilpo"
    """ilpo: Edwards et al.; ilpo-mp: clustering mode prior and pre-training (Sec. 4.2);
    guided: ILPO-MP plus the decaying pre-training term during latent learning (Eq. 10)."""
    expert: ExpertKind = "deterministic"
    """Kind of expert demonstrations recorded from the shipped expert."""
    noise: Annotated[float, Field(ge=0, le=1), NOT_BOOL] | Literal["paper"] = 0.2
    """Random-action probability of the noisy expert, or 'paper': the level at which our
    expert scores the paper's noisy return (MountainCar: -186; ilpo.experts.references)."""
    seed: Annotated[int, Field(ge=0, le=2**31 - 1), NOT_BOOL] = 0
    """Seed of network initialisation, batching, remapping and evaluation."""
    latents: Latents = None
    """Number of latent actions |Z|: an integer >= 2, 'auto' for the cluster-count selection of
    Sec. 6.3, 'paper' for the |Z| of the paper's Table 2 (its ILPO-MP experiments), or empty
    for the number of real actions (ILPO's default)."""
    dataset_size: Annotated[int, Field(ge=1, le=10_000_000), NOT_BOOL] = 50_000
    """Transitions recorded from the expert (ignored with ``dataset``)."""
    dataset_seed: Annotated[int, Field(ge=0, le=2**31 - 1), NOT_BOOL] = 0
    """Seed of the recorded dataset (the same data across training seeds, as in the paper)."""
    dataset: Annotated[str | None, Field(json_schema_extra={"pattern": NOT_BLANK})] = None
    """Path of a user's own state-only dataset file instead of recording one."""
    observation: ObservationSpace = "raw"
    """The space of every state the dataset, the latent model, the ARN and evaluation see: raw;
    expert (the expert's own frozen VecNormalize statistics, MountainCar and Acrobot); or
    standardized (the dataset's per-dimension mean and std)."""
    prior_features: PriorFeatures = "raw"
    """What the mode prior clusters: raw deltas s' - s; standardized deltas (per dimension);
    or no-binary (standardized deltas without the 0/1 dimensions, e.g. LunarLander's legs)."""
    network: NetworkConfig = NetworkConfig()
    """Shape of the latent model."""
    pretrain: PretrainConfig = PretrainConfig()
    """Pre-training (ILPO-MP and guided only)."""
    latent: LatentConfig = LatentConfig()
    """Latent policy learning."""
    remap: RemapConfig = RemapConfig()
    """Action remapping and evaluation."""
    collapse: CollapseConfig = CollapseConfig()
    """Mode-collapse detector."""
    reference_episodes: Annotated[int, Field(ge=1, le=100_000), NOT_BOOL] | None = None
    """Episodes of the expert and random reference returns, computed once per (env, expert
    weights, kind, noise) and cached under the data directory (100 or more give intervals of a
    few percent); empty: remap.final_episodes fresh episodes, as before."""
    log_every: Annotated[int, Field(ge=1, le=1_000_000), NOT_BOOL] = 10
    """Training steps per metrics point (losses are averaged over the window)."""
    threads: Annotated[int, Field(ge=1, le=256), NOT_BOOL] = 1
    """torch CPU threads (the networks are small: one thread is usually fastest)."""

    @field_validator("env")
    @classmethod
    def _known_env(cls, value: str) -> str:
        from ilpo.environments.registry import check_env_id

        check_env_id(value)
        return value

    @model_validator(mode="after")
    def _dataset_path(self) -> RunConfig:
        if self.dataset is not None and not self.dataset.strip(BLANK):
            raise ValueError("dataset: empty path")
        return self

    @model_validator(mode="after")
    def _paper_noise(self) -> RunConfig:
        if self.noise == "paper":
            from ilpo.experts.references import check_paper_noise

            check_paper_noise(self.env)
        return self

    @property
    def resolved_noise(self) -> float:
        """The noisy expert's random-action probability (``noise='paper'`` calibrated, cached)."""
        if self.noise == "paper":
            from ilpo.experts.references import calibrated_noise

            return calibrated_noise(self.env).noise
        return self.noise

    @model_validator(mode="after")
    def _observation_space(self) -> RunConfig:
        from ilpo.environments.registry import env_info
        from ilpo.experts.normalization import check_observation_space

        check_observation_space(self.observation, self.env)
        if self.prior_features != "raw" and env_info(self.env).pixels:
            raise ValueError(
                f"prior_features {self.prior_features!r}: image environments ({self.env}) "
                "cluster their fixed pooled-PCA reduction; use 'raw'"
            )
        return self

    @model_validator(mode="after")
    def _paper_latents(self) -> RunConfig:
        if self.latents == "paper" and paper_latents(self.env, self.expert) is None:
            raise ValueError(
                f"latents: the paper's Table 2 lists no |Z| for {self.env}; give an integer "
                f"or 'auto' (Table 2 lists {', '.join(paper_latents_envs())})"
            )
        return self

    @property
    def uses_mode_prior(self) -> bool:
        return self.method in MODE_PRIOR_METHODS

    def dataset_config(self) -> DatasetConfig:
        """The recording this run needs when it uses no dataset file of its own (for a pixel
        environment, the recording of its vector twin that ``ilpo.data.pixels`` renders)."""
        from ilpo.environments.registry import vector_twin

        return DatasetConfig(
            env=vector_twin(self.env),
            expert=self.expert,
            # (a deterministic recording ignores the noise: no calibration for it)
            noise=self.resolved_noise if self.expert == "noisy" else 0.0,
            size=self.dataset_size,
            seed=self.dataset_seed,
        )


class ExpertTrainConfig(FrozenConfig):
    """Training a PPO expert with stable-baselines3 (RL Zoo hyperparameters per environment)."""

    env: str = "CartPole-v1"
    """Environment to train the expert on."""
    seed: Annotated[int, Field(ge=0, le=2**31 - 1), NOT_BOOL] = 0
    """PPO seed."""
    timesteps: Annotated[int, Field(ge=1), NOT_BOOL] | None = None
    """Environment steps; empty for the RL Zoo budget of that environment."""
    eval_episodes: Annotated[int, Field(ge=1), NOT_BOOL] = 100
    """Deterministic episodes for the reported expert return."""

    @field_validator("env")
    @classmethod
    def _known_env(cls, value: str) -> str:
        from ilpo.environments.registry import check_env_id

        check_env_id(value, pixels=False)  # PPO experts act on vector states
        return value


def describe_fields(model: type[BaseModel]) -> dict[str, str]:
    """Field name -> help text, for CLIs and forms."""
    return {name: (f.description or "") for name, f in model.model_fields.items()}

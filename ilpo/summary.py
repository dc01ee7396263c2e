"""What a finished run says about itself: one typed summary from the pipeline to the dashboard.

``run_pipeline`` builds a ``RunSummary`` and writes it as ``summary.json``; the service stores
and serves the same model, the CLI and the experiment scripts read it. Field names are the
JSON keys of ``summary.json`` (the return curve's points keep their ``return`` key).

The outcome comes first: ``normalized_score`` = (return - random) / (expert - random), 1 at the
expert's level, 0 at a random policy's. The collapse verdict (``CollapseVerdict``) is computed
once, from every batch of the latent phase, never from the last batch alone.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from ilpo.atomic import write_atomic

SUMMARY_VERSION = 2

CollapseState = Literal[
    "healthy", "intermittent", "recovered", "collapsed", "uninformative", "not-run"
]
"""healthy: never flagged and rarely at the threshold; intermittent: never a whole window at
the threshold, but often there; recovered: flagged, healthy again at the end; collapsed:
flagged and still collapsed at the end; uninformative: diverse usage, but the latents carry
nothing (no mutual information, one mode of G, or no relation to the expert's actions);
not-run: no latent learning step."""

INTERMITTENT_FRACTION = 0.25
"""A run with at least this fraction of batches at or below the threshold, never for a whole
window, is ``intermittent`` rather than ``healthy``."""


class CollapseEvidence(BaseModel):
    """One signal's part in a collapse verdict: its rule, its last value, since when flagged."""

    model_config = ConfigDict(frozen=True)

    signal: str
    """``unique_latents`` (Fig. 1b) or a window signal of ``ilpo.diagnostics.signals``."""
    rule: str
    """When it flags, e.g. ``<= 0.45 for 5 windows``."""
    votes: bool
    """Whether it counts toward the collapse verdict (``collapse.signals``)."""
    flagged: bool
    """Flagged at the end of the phase."""
    value: float | None = None
    """Its last window's value."""
    first_flagged_step: int | None = None
    """The step its flag was first raised (when a live alert would fire)."""
    since: int | None = None
    """First step of its current flagged streak (None when not flagged now)."""


class CollapseVerdict(BaseModel):
    """The collapse verdict of a latent phase, from all of its batches (Sec. 3.2, Fig. 1b)."""

    model_config = ConfigDict(frozen=True)

    state: CollapseState
    collapsed: bool
    """Still collapsed at the end of latent learning (a whole window at the threshold)."""
    ever_collapsed: bool
    first_collapse_step: int | None = None
    """First step of the first window of batches at or below the threshold."""
    collapsed_fraction: float
    """Fraction of all latent batches with at most ``threshold`` unique latent actions."""
    flagged_fraction: float
    """Fraction of latent batches inside a flagged collapse (a whole window or more)."""
    longest_streak: int
    """Most consecutive batches at or below the threshold."""
    final_unique_latents: int
    """Unique latent actions of the last batch."""
    mean_unique_latents_end: float
    """Mean unique latent actions per batch over the last ``window`` batches."""
    steps: int
    threshold: int
    window: int
    verdict: str
    """The verdict in one sentence."""
    alarm_step: int | None = None
    """First step the combined detector raised a collapse (unique latents or a quorum)."""
    onset_step: int | None = None
    """The one collapse onset the verdict's sentence names: a collapsed run's start of its current
    streak at the line (or, collapsed by a quorum, the earliest start of the voting signals'
    streaks), a recovered run's first collapse; None without a collapse. Summaries written
    before this field lack it (the dashboard then derives it, static/js/outcome.js)."""
    evidence: list[CollapseEvidence] = Field(default_factory=list)
    """Every watched signal (the unique latents first), flagged or not."""


class DatasetSummary(BaseModel):
    model_config = ConfigDict(frozen=True)

    path: str
    size: int
    episodes: int | None = None
    expert: str | None = None
    noise: float | None = None
    episode_return_mean: float | None = None


class CurvePoint(BaseModel):
    """A greedy evaluation episode's return after ``step`` environment steps of remapping."""

    model_config = ConfigDict(frozen=True, populate_by_name=True, serialize_by_alias=True)

    step: int
    value: float = Field(alias="return")


class RemapRun(BaseModel):
    """One of the ``remap.repeats`` independent remappings of the frozen latent policy."""

    model_config = ConfigDict(frozen=True)

    seed: int
    final_return: float
    return_curve: list[CurvePoint]


class FrameRow(BaseModel):
    """One dataset state of a ``FramePreview``: artifact names of its PNG frames."""

    row: int
    """Index of the transition in the dataset."""
    current: str
    """The state's newest frame."""
    real: str
    """The real next frame."""
    predicted: list[str]
    """The next frame G predicts for each latent action z (index = z)."""
    picked: int
    """argmax_z pi(z|s): the latent action the policy picks."""
    best: int
    """The z whose prediction is nearest the real next frame (pixel squared error)."""


class FramePreview(BaseModel):
    """Predicted next frames of a pixel run; all z alike is the picture of mode collapse."""

    latents: int
    size: int
    """Side of the square frames, in pixels."""
    rows: list[FrameRow]


class NativeReport(BaseModel):
    """Which path a run's batched loops took (``ilpo.native.report``): the two differ at float
    rounding, so a run names its path, and the build it loaded."""

    model_config = ConfigDict(frozen=True)

    path: Literal["native", "torch"]
    """``native``: ``ilpo.native``'s compiled loops where they take the pass; ``torch``: none."""
    reason: str | None = None
    """Why ``torch``: no library, ILPO_NATIVE=0, a GPU, a single run (no stacked seeds)."""
    threads: int | None = None
    """``native``: the threads the stacked seeds are split over (the run's torch threads)."""
    variant: str | None = None
    """The library's build (``avx2``, ``x86-64``, ``generic``), when one was loaded."""
    sha256: str | None = None
    """The loaded library file's hash (16 hex digits)."""
    origin: str | None = None
    """``prebuilt`` (built ahead of time or cached) or ``compiled`` (by this run's process)."""


class RunSummary(BaseModel):
    """``summary.json``. Every field is optional: a stopped run has fewer, and external
    training scripts send what they have (their extra fields are kept)."""

    model_config = ConfigDict(extra="allow", frozen=True)

    version: int = SUMMARY_VERSION
    status: Literal["running", "succeeded", "stopped", "failed"] | None = None
    """The pipeline's own ending (external runs report theirs beside the summary)."""
    config: dict[str, Any] | None = None
    """The run's validated ``RunConfig`` as JSON."""
    env: str | None = None
    method: str | None = None
    expert: str | None = None
    seed: int | None = None
    n_actions: int | None = None
    dataset: DatasetSummary | None = None
    latents: int | None = None
    """|Z| of the run."""
    latents_source: str | None = None
    """given, actions (ILPO's default |Z| = number of actions) or auto (Sec. 6.3)."""
    cluster_sizes: list[int] | None = None
    pretrain: dict[str, float] | None = None
    """Last pre-training window's metrics (Eq. 9)."""
    latent: dict[str, float] | None = None
    """Last latent-learning window's metrics (Eqs. 5, 6, 10)."""
    collapse: CollapseVerdict | None = None
    final_return: float | None = None
    """Mean of the final greedy episodes after every remapping."""
    final_returns: list[float] | None = None
    return_curve: list[CurvePoint] | None = None
    remap_runs: list[RemapRun] | None = None
    zstar_counts: list[int] | None = None
    expert_return: float | None = None
    random_return: float | None = None
    normalized_score: float | None = None
    """(final_return - random_return) / (expert_return - random_return)."""
    stopped: str | None = None
    timings: dict[str, float] | None = None
    """Wall seconds per phase; for a member of a group (``ensemble_size`` set), the group's."""
    ensemble_size: int | None = None
    """Seeds trained together with this one by ``ilpo.running.group.run_group`` (None: alone)."""
    native: NativeReport | None = None
    """The path the run's batched loops took (absent from summaries written before it)."""
    frames: FramePreview | None = None
    """Pixel runs: G's predicted next frame per latent action beside the real one, for a few
    dataset states, after latent learning (PNG artifacts; ``ilpo.data.frames``)."""


def normalized_score(
    value: float | None, expert: float | None, random: float | None
) -> float | None:
    """(value - random) / (expert - random): 1 is the expert's level, 0 a random policy's."""
    if value is None or expert is None or random is None or expert == random:
        return None
    return (value - random) / (expert - random)


def read_summary(text: str) -> RunSummary:
    """A ``summary.json``'s text as a ``RunSummary`` (pydantic.ValidationError if malformed)."""
    return RunSummary.model_validate_json(text)


SUMMARY_FILE = "summary.json"
"""A run directory's summary: written once, when the run ends, so it marks a finished run."""


def summary_on_disk(directory: Path) -> RunSummary | None:
    """The summary in a run directory, None while there is none (or it is not a summary)."""
    try:
        return read_summary((Path(directory) / SUMMARY_FILE).read_text())
    except (OSError, ValueError):  # pydantic's ValidationError is a ValueError
        return None


def write_summary_file(summary: RunSummary, directory: Path) -> None:
    """Writes ``summary.json`` atomically: readers see no file or the whole one, never a part."""
    write_atomic(Path(directory) / SUMMARY_FILE, summary.model_dump_json(indent=2) + "\n")

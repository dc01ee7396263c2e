"""run_group: S seeds of one group trained together write what S single runs would."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from ilpo import native
from ilpo.running.group import run_group
from ilpo.running.pipeline import run_pipeline
from ilpo.summary import read_summary
from ilpo.testing import tiny_run_config
from ilpo.training.callbacks import Callback
from ilpo.training.sinks import MemorySink, read_jsonl

SEEDS = [4, 1]
OUTPUTS = {"metrics.jsonl", "summary.json", "latent_model.pt", "arn.pt"}


def _latent_points(sink: MemorySink) -> list[tuple[int, dict[str, float]]]:
    return [(s, m) for s, m in sink.points if any(k.startswith("latent/") for k in m)]


@pytest.mark.parametrize("method", ["ilpo", "guided"])
def test_each_member_writes_what_its_single_run_writes(tmp_path: Path, method: str) -> None:
    config = tiny_run_config(method=method, remap={"repeats": 2})
    # Given the single runs of two seeds
    singles, single_sinks = [], []
    for seed in SEEDS:
        sink = MemorySink()
        singles.append(run_pipeline(config.model_copy(update={"seed": seed}),
                                    tmp_path / f"single{seed}", sink=sink))  # fmt: skip
        single_sinks.append(sink)
    # When the same seeds run as one group
    sinks = [MemorySink(), MemorySink()]
    outs = [tmp_path / f"member{seed}" for seed in SEEDS]
    summaries = run_group(config, SEEDS, outs, sinks=sinks)
    # Then every member's directory holds the same files, with its own seed
    for i, seed in enumerate(SEEDS):
        single_dir, member_dir = tmp_path / f"single{seed}", outs[i]
        assert {p.name for p in member_dir.iterdir()} == OUTPUTS
        summary = read_summary((member_dir / "summary.json").read_text())
        assert summary == summaries[i]
        assert summary.status == "succeeded" and summary.seed == seed
        assert summary.config is not None and summary.config["seed"] == seed
        assert summary.ensemble_size == 2
        single = singles[i]
        # the path each took: a single run torch's, the group its stacked loops' (or torch's)
        assert single.native is not None and single.native.path == "torch"
        assert summary.native == native.report()
        # the same fields are filled (timings and ensemble_size describe the group)
        filled = {k for k, v in summary.model_dump().items() if v is not None}
        assert filled == {k for k, v in single.model_dump().items() if v is not None} | {
            "ensemble_size"
        }
        assert summary.model_dump(include={"dataset", "latents", "cluster_sizes"}) == (
            single.model_dump(include={"dataset", "latents", "cluster_sizes"})
        )
        assert summary.expert_return == single.expert_return
        assert summary.random_return == single.random_return
        assert [r.seed for r in summary.remap_runs or []] == [
            r.seed for r in single.remap_runs or []
        ]
        assert summary.collapse is not None and single.collapse is not None
        assert summary.collapse.steps == single.collapse.steps
        # metrics.jsonl: the same points, keys and steps
        rows, single_rows = (
            read_jsonl(member_dir / "metrics.jsonl"),
            read_jsonl(single_dir / "metrics.jsonl"),
        )
        assert [(r["step"], sorted(r)) for r in rows] == [
            (r["step"], sorted(r)) for r in single_rows
        ]
        # the latent phase's metrics are the single run's, to float tolerance
        group_latent, single_latent = _latent_points(sinks[i]), _latent_points(single_sinks[i])
        assert [s for s, _ in group_latent] == [s for s, _ in single_latent]
        for (_, a), (_, b) in zip(single_latent, group_latent, strict=True):
            assert list(a) == list(b)
            # float32, and where ilpo.native compiled the group's products sum in another order
            # than torch's: mode_separation divides by the batch's mean |delta| (MountainCar's
            # deltas are ~1e-3), so its rounding shows at 1e-4
            np.testing.assert_allclose(list(b.values()), list(a.values()), rtol=1e-3, atol=1e-5)
        # the saved weights load into the same state-dict layout
        for name in ("latent_model.pt", "arn.pt"):
            got = torch.load(member_dir / name, weights_only=True)
            want = torch.load(single_dir / name, weights_only=True)
            assert {k: v.shape for k, v in got.items()} == {k: v.shape for k, v in want.items()}
        assert json.loads((member_dir / "summary.json").read_text())["seed"] == seed


class StopIn(Callback):
    def __init__(self, phase: str) -> None:
        self.phase = phase

    def on_step(self, phase: str, step: int, total: int) -> bool:
        return not (phase == self.phase and step == 3)


def test_a_stopped_member_ends_alone(tmp_path: Path) -> None:
    config = tiny_run_config(method="ilpo-mp")
    outs = [tmp_path / "a", tmp_path / "b", tmp_path / "c"]
    summaries = run_group(
        config, [0, 1, 2], outs, callbacks=[StopIn("pretrain"), None, StopIn("remap")]
    )
    assert [s.status for s in summaries] == ["stopped", "succeeded", "stopped"]
    assert summaries[0].stopped == "stopped by callback during pretrain at step 3"
    assert summaries[0].pretrain is None and summaries[0].latent is None
    assert not (outs[0] / "latent_model.pt").exists()
    assert summaries[2].stopped == "stopped by callback during remap at step 3"
    assert (outs[2] / "latent_model.pt").exists() and not (outs[2] / "arn.pt").exists()
    assert summaries[1].final_return is not None
    for out in outs:
        assert read_summary((out / "summary.json").read_text()).status in ("stopped", "succeeded")


def test_group_arguments_are_checked(tmp_path: Path) -> None:
    config = tiny_run_config()
    with pytest.raises(ValueError, match="distinct"):
        run_group(config, [1, 1], [tmp_path / "a", tmp_path / "b"])
    with pytest.raises(ValueError, match="one entry per member"):
        run_group(config, [1, 2], [tmp_path / "a"])
    with pytest.raises(ValueError, match="its own output directory"):
        run_group(config, [1, 2], [tmp_path / "a", tmp_path / "a"])


def test_the_group_remaps_all_members_as_remap_repeats_does_one_by_one() -> None:
    # Given two frozen latent policies and a run config with 2 remappings each
    from ilpo.networks.vector import LatentModel
    from ilpo.running.group import _evaluate_members, _remap_members, member_configs
    from ilpo.running.pipeline import evaluate_repeats, remap_repeats
    from ilpo.training.sinks import NullSink

    config = tiny_run_config(remap={"steps": 60, "repeats": 2, "final_episodes": 2})
    configs = member_configs(config, [3, 4])
    models = []
    for seed in (3, 4):
        torch.manual_seed(seed)
        models.append(LatentModel(4, 2))
    cbs, sinks = [Callback(), Callback()], [MemorySink(), MemorySink()]
    # When the group's stage remaps and evaluates them all at once
    remaps = _remap_members(models, configs, sinks, cbs, torch.device("cpu"))
    fields = _evaluate_members(models, configs, remaps, [NullSink()] * 2, cbs, torch.device("cpu"))
    # Then each member gets what its single run's remap_repeats + evaluate_repeats give
    for model, c, remap, got, sink in zip(models, configs, remaps, fields, sinks, strict=True):
        single_sink = MemorySink()
        results, seeds = remap_repeats(model, c, single_sink, Callback())
        want = evaluate_repeats(model, c, results, seeds, NullSink(), Callback())
        assert remap.seeds == seeds and isinstance(got, dict)
        assert got["final_returns"] == want["final_returns"]
        assert got["zstar_counts"] == want["zstar_counts"]
        assert [p.value for p in got["return_curve"]] == [p.value for p in want["return_curve"]]
        got_loss, want_loss = sink.series("remap/loss"), single_sink.series("remap/loss")
        assert want_loss and [s for s, _ in got_loss] == [s for s, _ in want_loss]
        assert [v for _, v in got_loss] == pytest.approx([v for _, v in want_loss], rel=1e-4)


def test_a_member_stopping_in_the_batched_remap_stops_alone() -> None:
    from ilpo.networks.vector import LatentModel
    from ilpo.running.group import _remap_members, member_configs

    class StopAt(Callback):
        def on_step(self, phase: str, step: int, total: int) -> bool:
            return not (phase == "remap" and step >= 10)

    config = tiny_run_config(remap={"steps": 40, "repeats": 1})
    configs = member_configs(config, [0, 1])
    models = [LatentModel(4, 2), LatentModel(4, 2)]
    remaps = _remap_members(
        models, configs, [MemorySink(), MemorySink()], [StopAt(), Callback()], torch.device("cpu")
    )
    assert remaps[0].stopped and "remap at step 10" in remaps[0].stopped
    assert remaps[1].stopped is None and len(remaps[1].results) == 1

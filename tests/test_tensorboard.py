"""``--sink tensorboard DIR``: event files with the metrics' own names, read back by our
reader and by TensorBoard's (where it is installed)."""

from __future__ import annotations

import json
import math
import struct
from pathlib import Path

import numpy as np
import pytest

from ilpo.cli import main
from ilpo.training import tensorboard as tb
from ilpo.training.sinks import make_sink, read_jsonl

POINTS = [
    (0, {"latent/loss_min": 0.5, "latent/unique_latents": 3.0}),
    (10, {"latent/loss_min": 0.25, "latent/unique_latents": 2.0}),
    (0, {"remap/loss": 1.5}),
    (30, {"eval/return": 187.0, "eval/nan": float("nan")}),
]


def f32(x: float) -> float:
    return struct.unpack("<f", struct.pack("<f", x))[0]


def write_points(directory: Path) -> Path:
    sink = make_sink("tensorboard", directory)
    for step, metrics in POINTS:
        sink.write(step, metrics)
    sink.close()
    (path,) = directory.glob("events.out.tfevents.*")
    return path


def test_crc32c_and_its_mask_are_tfrecords() -> None:
    assert tb.crc32c(b"123456789") == 0xE3069283  # the Castagnoli check value
    assert tb.crc32c(b"") == 0
    # a record's framing: length, masked CRC of the length, payload, masked CRC of it
    record = tb.frame(b"abc")
    assert record[:8] == struct.pack("<Q", 3) and record[12:15] == b"abc"
    crc = tb.crc32c(b"abc")
    assert struct.unpack("<I", record[15:])[0] == ((crc >> 15 | crc << 17) + 0xA282EAD8) % 2**32


def test_the_event_file_reads_back_with_every_point(tmp_path: Path) -> None:
    path = write_points(tmp_path)
    events = tb.read_events(path)
    assert events[0].file_version == "brain.Event:2" and not events[0].scalars
    assert [(e.step, list(e.scalars)) for e in events[1:]] == [(s, list(m)) for s, m in POINTS]
    series = tb.read_scalars(tmp_path)
    assert series["latent/loss_min"] == [(0, 0.5), (10, 0.25)]
    assert series["eval/return"] == [(30, 187.0)] and math.isnan(series["eval/nan"][0][1])
    assert all(e.wall_time > 1e9 for e in events)


def test_a_corrupt_record_is_refused_and_a_cut_one_ends_the_file(tmp_path: Path) -> None:
    path = write_points(tmp_path)
    data = bytearray(path.read_bytes())
    path.write_bytes(bytes(data[:-3]))  # a writer still running: the last record is cut
    assert len(tb.read_events(path)) == len(POINTS)  # the header and all but the last
    data[-6] ^= 0xFF
    path.write_bytes(bytes(data))
    with pytest.raises(ValueError, match="corrupt record"):
        tb.read_events(path)


def test_tensorboards_own_reader_reads_the_points(tmp_path: Path) -> None:
    pytest.importorskip("tensorboard")
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    write_points(tmp_path)
    acc = EventAccumulator(str(tmp_path))
    acc.Reload()
    tags = set(acc.Tags()["scalars"])
    assert tags == {k for _, m in POINTS for k in m}
    assert [(s.step, s.value) for s in acc.Scalars("latent/loss_min")] == [(0, 0.5), (10, 0.25)]
    assert [(s.step, s.value) for s in acc.Scalars("latent/unique_latents")] == [(0, 3), (10, 2)]
    assert acc.Scalars("eval/return")[0].value == 187.0


def test_ilpo_run_passes_its_sinks_to_the_pipeline(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The flags reach the run: a stand-in pipeline writes through the sink it is given."""
    from ilpo.running import pipeline
    from ilpo.summary import RunSummary

    def fake_pipeline(config: object, out: Path, sink: object, callback: object) -> RunSummary:
        assert sink is not None
        for step, metrics in POINTS:
            sink.write(step, metrics)  # type: ignore[attr-defined]
        sink.close()  # type: ignore[attr-defined]
        return RunSummary(status="succeeded")

    monkeypatch.setattr(pipeline, "run_pipeline", fake_pipeline)
    logdir, csv = tmp_path / "tb", tmp_path / "m.csv"
    argv = ["run", "--env", "CartPole-v1", "--out", str(tmp_path / "run"), "--quiet"]
    assert main([*argv, "--sink", "tensorboard", str(logdir), "--sink", "csv", str(csv)]) == 0
    assert tb.read_scalars(logdir)["latent/loss_min"] == [(0, 0.5), (10, 0.25)]
    assert "10,latent/loss_min,0.25" in csv.read_text()


@pytest.mark.slow  # a whole (tiny) run: ~15 s idle
def test_ilpo_run_writes_the_jsonl_metrics_to_tensorboard_too(tmp_path: Path) -> None:
    out, logdir = tmp_path / "run", tmp_path / "tb"
    argv = [
        "run", "--env", "CartPole-v1", "--method", "ilpo-mp", "--seed", "0",
        "--dataset-size", "300", "--pretrain.epochs", "1", "--latent.epochs", "1",
        "--remap.steps", "60", "--remap.eval-every", "30", "--remap.final-episodes", "1",
        "--log-every", "5", "--quiet", "--out", str(out),
        "--sink", "tensorboard", str(logdir), "--sink", "csv", str(tmp_path / "m.csv"),
    ]  # fmt: skip
    assert main(argv) == 0
    rows = read_jsonl(out / "metrics.jsonl")
    expected: dict[str, list[tuple[int, float]]] = {}
    for row in rows:
        for key, value in row.items():
            if key != "step":
                nan = float("nan")
                expected.setdefault(key, []).append(
                    (int(row["step"]), nan if value is None else f32(value))
                )  # type: ignore[arg-type]
    series = tb.read_scalars(logdir)
    assert set(series) == set(expected)
    assert {k.split("/")[0] for k in series} >= {"pretrain", "latent", "remap", "eval"}
    for key, points in expected.items():
        got = np.array(series[key], dtype=float)
        np.testing.assert_array_equal(got, np.array(points, dtype=float), err_msg=key)
    assert json.loads((out / "summary.json").read_text())["status"] == "succeeded"
    assert (tmp_path / "m.csv").read_text().startswith("step,key,value")


def test_an_unknown_sink_is_a_usage_error(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    argv = ["run", "--env", "CartPole-v1", "--out", str(tmp_path), "--sink", "wandb", "x"]
    assert main(argv) == 2
    assert "unknown sink 'wandb'" in capsys.readouterr().err


def test_the_csv_sink_writes_long_format_rows(tmp_path: Path) -> None:
    # `--sink csv PATH`: one step,key,value row per metric, the header once across reopenings
    import csv

    from ilpo.training.sinks import make_sink

    path = tmp_path / "m.csv"
    sink = make_sink("csv", path)
    sink.write(1, {"latent/loss_min": 0.5, "latent/unique_latents": 3.0})
    sink.close()
    again = make_sink("csv", path)
    again.write(2, {"eval/return": -200.0})
    again.close()
    rows = list(csv.reader(path.open()))
    assert rows == [
        ["step", "key", "value"],
        ["1", "latent/loss_min", "0.5"],
        ["1", "latent/unique_latents", "3.0"],
        ["2", "eval/return", "-200.0"],
    ]

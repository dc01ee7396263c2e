"""Pong from pixels through the product: ``ilpo run``, groups, predicted-frame previews, and
clear messages for pixel input that does not fit."""

from __future__ import annotations

import json
import struct
import zlib
from pathlib import Path

import numpy as np
import pytest
import torch

from ilpo.cli import main
from ilpo.config import DatasetConfig, ExpertTrainConfig, RemapConfig
from ilpo.data.datasets import load_dataset, record_dataset, save_dataset
from ilpo.data.frames import png_bytes, to_uint8
from ilpo.data.pixels import get_pixel_dataset, render_pixel_dataset
from ilpo.networks.pixel import PixelLatentModel, scale_frames
from ilpo.networks.vector import LatentModel
from ilpo.remapping.single import remap_actions
from ilpo.running.group import run_group
from ilpo.testing import TINY_PIXEL_BUDGETS, tiny_pixel_run_config
from ilpo.training.callbacks import Callback
from ilpo.training.sinks import NullSink

TINY_FLAGS = [
    "--env", "ilpo/PongPixels-v0", "--dataset-size", "64", "--latents", "3",
    "--pretrain.epochs", "1", "--pretrain.batch-size", "32", "--latent.epochs", "1",
    "--latent.batch-size", "32", "--remap.steps", "20", "--remap.batch-size", "8",
    "--remap.eval-every", "20", "--remap.final-episodes", "1", "--log-every", "1",
]  # fmt: skip


def read_png(data: bytes) -> np.ndarray:
    """Decodes the 8-bit grey, filter-0 PNGs of ``ilpo.data.frames`` (independently of it)."""
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    pos, idat, size = 8, b"", None
    while pos < len(data):
        (length,) = struct.unpack(">I", data[pos : pos + 4])
        tag, body = data[pos + 4 : pos + 8], data[pos + 8 : pos + 8 + length]
        (crc,) = struct.unpack(">I", data[pos + 8 + length : pos + 12 + length])
        assert crc == zlib.crc32(tag + body) & 0xFFFFFFFF
        if tag == b"IHDR":
            w, h, depth, colour = struct.unpack(">IIBB", body[:10])
            assert (depth, colour) == (8, 0)
            size = (h, w)
        elif tag == b"IDAT":
            idat += body
        pos += 12 + length
    assert size is not None
    rows = np.frombuffer(zlib.decompress(idat), np.uint8).reshape(size[0], size[1] + 1)
    assert (rows[:, 0] == 0).all()
    return rows[:, 1:]


def test_png_round_trip() -> None:
    img = np.arange(64 * 32, dtype=np.uint32).reshape(32, 64).astype(np.uint8)
    assert np.array_equal(read_png(png_bytes(img)), img)


def test_tiny_pixel_pong_runs_end_to_end_with_frame_previews(tmp_path: Path, capsys) -> None:
    out = tmp_path / "run"
    code = main(["run", "--quiet", "--method", "ilpo-mp", "--out", str(out), *TINY_FLAGS])
    assert code == 0, capsys.readouterr().err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "succeeded" and summary["env"] == "ilpo/PongPixels-v0"
    assert summary["latents"] == 3 and sum(summary["cluster_sizes"]) == 64
    assert summary["dataset"]["size"] == 64 and "PongPixels" in summary["dataset"]["path"]
    assert summary["pretrain"] and summary["latent"] and summary["final_return"] is not None
    assert summary["expert_return"] is not None and summary["random_return"] is not None
    metrics = [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines()]
    names = {k for m in metrics for k in m}
    assert {"pretrain/loss_total", "latent/loss_total", "remap/loss", "eval/final_return"} <= names

    # The previews show the dataset's real next frame and the trained G's prediction per z.
    frames = summary["frames"]
    assert frames["latents"] == 3 and frames["size"] == 64 and len(frames["rows"]) == 3
    data = load_dataset(summary["dataset"]["path"])
    model = PixelLatentModel((64, 64, 2), 3)
    model.load_state_dict(torch.load(out / "latent_model.pt", weights_only=True))
    model.eval()
    for row in frames["rows"]:
        i = row["row"]
        real = read_png((out / row["real"]).read_bytes())
        assert np.array_equal(real, data.transitions.next_states[i, :, :, -1])
        assert np.array_equal(read_png((out / row["current"]).read_bytes()),
                              data.transitions.states[i, :, :, -1])  # fmt: skip
        s = torch.from_numpy(data.transitions.states[i : i + 1])
        with torch.no_grad():
            deltas = model.predict_deltas(model.encode_features(s))[0]  # (|Z|, 2, 64, 64)
            picked = int(model.greedy_latent(s)[0])
        assert row["picked"] == picked
        for z, name in enumerate(row["predicted"]):
            expected = to_uint8(scale_frames(s)[0, -1] + deltas[z, -1])
            assert np.array_equal(read_png((out / name).read_bytes()), expected)


def test_pixel_group_runs_each_member_as_its_single_run(tmp_path: Path) -> None:
    config = tiny_pixel_run_config(method="ilpo")
    dirs = [tmp_path / "s0", tmp_path / "s1"]
    summaries = run_group(config, [0, 1], dirs)
    assert [s.status for s in summaries] == ["succeeded", "succeeded"]
    assert [s.seed for s in summaries] == [0, 1] and all(s.frames for s in summaries)
    w0, w1 = (torch.load(d / "latent_model.pt", weights_only=True) for d in dirs)
    assert any(not torch.equal(w0[k], w1[k]) for k in w0)  # different seeds, different models


def _vector_pong(root: Path) -> Path:
    dataset = record_dataset(DatasetConfig(env="ilpo/Pong-v0", size=40, seed=3))
    return save_dataset(dataset, root / "vector.npz")


@pytest.mark.parametrize(
    ("make", "message"),
    [
        ("vector", "are not images"),
        ("float", "dtype float32"),
        ("stack1", "re-render the dataset with frame_stack=2"),
    ],
)
def test_pixel_dataset_that_does_not_fit_gets_exit_code_2(
    tmp_path: Path, capsys, make: str, message: str
) -> None:
    vector_path = _vector_pong(tmp_path)
    vector = load_dataset(vector_path)
    path = tmp_path / f"{make}.npz"
    if make == "vector":
        path = vector_path
    elif make == "stack1":
        save_dataset(render_pixel_dataset(vector, frame_stack=1), path)
    else:
        ds = render_pixel_dataset(vector)
        tr = ds.transitions
        bad = type(tr)(tr.states.astype(np.float32), tr.next_states.astype(np.float32),
                       tr.episodes)  # fmt: skip
        save_dataset(type(ds)(bad, ds.metadata, ds.actions), path)
    code = main(["run", "--quiet", "--out", str(tmp_path / "o"), *TINY_FLAGS,
                 "--dataset", str(path)])  # fmt: skip
    err = capsys.readouterr().err
    assert code == 2 and message in err and "Traceback" not in err, err


def test_a_vector_model_cannot_remap_an_image_env() -> None:
    with pytest.raises(ValueError, match="cannot take the image observations"):
        remap_actions(LatentModel(6, 3), "ilpo/PongPixels-v0", RemapConfig(steps=1), seed=0,
                      sink=NullSink(), callback=Callback(), log_every=1)  # fmt: skip


def test_image_model_of_another_frame_stack_is_refused(tmp_path: Path) -> None:
    model = PixelLatentModel((64, 64, 1), 3)
    with pytest.raises(ValueError, match="frame stacks do not match"):
        remap_actions(model, "ilpo/PongPixels-v0", RemapConfig(steps=1), seed=0,
                      sink=NullSink(), callback=Callback(), log_every=1)  # fmt: skip


def test_recording_and_expert_training_stay_vector_only() -> None:
    for cls in (DatasetConfig, ExpertTrainConfig):
        with pytest.raises(ValueError, match="vector states only"):
            cls(env="ilpo/PongPixels-v0")
    # the pixel data of a run is the rendering of its vector twin's recording
    config = tiny_pixel_run_config()
    assert config.dataset_config().env == "ilpo/Pong-v0"
    data, _, _ = get_pixel_dataset(config.dataset_config())
    assert data.transitions.states.shape[1:] == (64, 64, 2) and TINY_PIXEL_BUDGETS

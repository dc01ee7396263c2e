"""Predicted next frames of a pixel run, written as small PNG artifacts.

For a few fixed dataset states the latent model's generator G(s, z) predicts the next frame
for every latent action z; beside the real next frame this is the clearest picture of mode
collapse (every z predicting the same frame) and of what each latent action learned. The
run page draws them from ``RunSummary.frames`` (``FramePreview``) and the artifacts endpoint.

Only the newest frame of each stack is drawn: the older one is the current state's.
PNGs are encoded here (grey, 8 bit, zlib) so that no image library is needed.
"""

from __future__ import annotations

import struct
import zlib
from pathlib import Path

import numpy as np
import torch

from ilpo.data.datasets import Transitions
from ilpo.networks.pixel import PixelLatentModel, scale_frames
from ilpo.summary import FramePreview, FrameRow

PREVIEW_STATES = 3


def png_bytes(image: np.ndarray) -> bytes:
    """A (H, W) uint8 grey image as PNG bytes."""
    if image.ndim != 2 or image.dtype != np.uint8:
        raise ValueError(f"expected a (H, W) uint8 image, got {image.shape} {image.dtype}")
    h, w = image.shape

    def chunk(tag: bytes, data: bytes) -> bytes:
        crc = zlib.crc32(tag + data) & 0xFFFFFFFF
        return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", crc)

    raw = b"".join(b"\x00" + image[r].tobytes() for r in range(h))  # filter 0 per row
    header = struct.pack(">IIBBBBB", w, h, 8, 0, 0, 0, 0)  # 8-bit greyscale
    return (
        b"\x89PNG\r\n\x1a\n"
        + chunk(b"IHDR", header)
        + chunk(b"IDAT", zlib.compress(raw, 9))
        + chunk(b"IEND", b"")
    )


def to_uint8(frames: torch.Tensor) -> np.ndarray:
    """Model-scale frames in [-1, 1] -> uint8 0..255."""
    return ((frames.clamp(-1, 1) + 1.0) * 127.5).round().to(torch.uint8).numpy()


def preview_rows(n: int, count: int = PREVIEW_STATES) -> list[int]:
    """Fixed, evenly spread dataset rows (the same for every run of a dataset)."""
    return sorted({int(r) for r in np.linspace(0, n - 1, min(count, n))})


@torch.no_grad()
def write_frame_previews(
    model: PixelLatentModel, data: Transitions, out: Path, count: int = PREVIEW_STATES
) -> FramePreview:
    """Writes frames-s{i}-{current,real,z<k>}.png into ``out``; returns their description."""
    was_training = model.training
    model.eval()
    rows = preview_rows(len(data), count)
    states = torch.from_numpy(data.states[rows])
    features = model.encode_features(states)
    picked = model.policy_logits(features.code).argmax(dim=1)
    # s + G(s, z) in the model's [-1, 1] scale: (B, |Z|, C, H, W), the newest frame drawn.
    predicted = (scale_frames(states)[:, None] + model.predict_deltas(features)).clamp(-1, 1)
    real = scale_frames(torch.from_numpy(data.next_states[rows]))
    errors = (predicted - real[:, None]).pow(2).flatten(2).sum(dim=2)  # (B, |Z|)
    model.train(was_training)
    out_rows = []
    for i, row in enumerate(rows):
        name = f"frames-s{i}"
        images = {
            f"{name}-current.png": to_uint8(scale_frames(states[i : i + 1])[0, -1]),
            f"{name}-real.png": to_uint8(real[i, -1]),
        }
        z_names = [f"{name}-z{z}.png" for z in range(model.n_latents)]
        images.update({zn: to_uint8(predicted[i, z, -1]) for z, zn in enumerate(z_names)})
        for file, image in images.items():
            (out / file).write_bytes(png_bytes(image))
        out_rows.append(
            FrameRow(
                row=row,
                current=f"{name}-current.png",
                real=f"{name}-real.png",
                predicted=z_names,
                picked=int(picked[i]),
                best=int(errors[i].argmin()),
            )
        )
    return FramePreview(latents=model.n_latents, size=model.obs_shape[0], rows=out_rows)

"""The image networks of ILPO (reference "Pixel states"), with the vector models' interface.

- ``ConvEncoder``: conv 4x4 stride 2 pad 1 down to a 1x1 bottleneck, LeakyReLU(0.2) before
  each conv but the first, no batch norm; channels 15, 30, 60, 120 and then 120 (pix2pix's
  cap at 8 x 15) for the remaining halvings: 64x64 -> 32, 16, 8, 4, 2, 1.
- ``PixelLatentModel``: the encoder's 120-d bottleneck is the state code; pi(z|s) is a linear
  head on LeakyReLU(code); G(s, z) embeds one-hot z (Linear |Z| -> 120, as the vector model)
  and concatenates [LeakyReLU(code), LeakyReLU(embed(z))] at the bottleneck, then a U-Net of
  transposed convs 4x4 stride 2 (ReLU before each, pix2pix's decoder) whose input at every
  resolution is the concatenation of the previous decoder output and the encoder activation
  of that resolution (skip connection); the last layer is linear and predicts the delta image
  in the scale of the inputs ([-1, 1] frames, so deltas in [-2, 2]).
- ``PixelActionRemapper``: the ARN with its own conv encoder and the vector ARN's head.

Weights of convs and transposed convs are N(0, 0.02), biases zero (the reference); the linear
layers (policy head, z embedding, ARN head) are Xavier-uniform with zero bias, like their
vector counterparts.

Inputs are raw observations, (B, H, W, C) in 0..255 (uint8, or float in that range), channels
last as the environment gives them; ``scale_frames`` is the one place they become (B, C, H,
W) floats in [-1, 1]. Predictions and delta targets are in that model layout and scale, and
``forward`` flattens them to (B, |Z|, C*H*W) so that ``ilpo.losses`` apply unchanged.

All |Z| decodings run in one pass of B x |Z| rows; the part of each decoder layer that does
not depend on z (the skip's share of the transposed conv, and the state code's share at the
bottleneck) is computed once for the B rows and broadcast, as ``PairLinear`` does in the
vector model.

Interface (the same calls as ``ilpo.networks.vector``, plus one for the skips):

    logits, predictions = model(states)           # (B, |Z|), (B, |Z|, C*H*W)
    code = model.encode(states)                   # (B, 120): the state code (z* distances)
    logits = model.policy_logits(code)
    features = model.encode_features(states)      # PixelCode: code + encoder skips
    deltas = model.predict_deltas(features)       # (B, |Z|, C, H, W)

``predict_deltas`` needs the skips, so it takes the ``PixelCode`` of ``encode_features``
rather than the bare code; it refuses a bare tensor with a message saying so.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from ilpo.networks.vector import (
    ActionRemapper,
    LatentModel,
    ModuleWeights,
    leaky,
    remap_head,
    xavier_init,
)

BASE_CHANNELS = 15
MAX_MULT = 8  # channels stop doubling at 8 x 15 = 120, as in pix2pix
INIT_STD = 0.02


def scale_frames(frames: torch.Tensor) -> torch.Tensor:
    """Raw (B, H, W, C) observations in 0..255 -> (B, C, H, W) float32 in [-1, 1]."""
    return frames.permute(0, 3, 1, 2).to(torch.float32) * (1.0 / 127.5) - 1.0


def delta_target(states: torch.Tensor, next_states: torch.Tensor) -> torch.Tensor:
    """Delta = s' - s of raw observations in the model's layout and scale: (B, C*H*W)."""
    return (scale_frames(next_states) - scale_frames(states)).flatten(1)


def channel_plan(size: int, base: int = BASE_CHANNELS, max_mult: int = MAX_MULT) -> list[int]:
    """Output channels of each encoder conv for a size x size image (one conv per halving)."""
    if size < 2 or size & (size - 1):
        raise ValueError(
            f"image side {size} is not a power of two >= 2: the encoder halves it down to 1x1"
        )
    depth = int(np.log2(size))
    return [base * min(2**i, max_mult) for i in range(depth)]


def check_image_shape(obs_shape: tuple[int, ...]) -> tuple[int, int, int]:
    """(H, W, C) of an image observation; clear messages otherwise."""
    if len(obs_shape) != 3:
        raise ValueError(
            f"observations of shape {obs_shape} are not images (H, W, C): use the vector "
            "LatentModel (ilpo.networks.pixel.make_latent_model chooses)"
        )
    h, w, c = (int(d) for d in obs_shape)
    if h != w:
        raise ValueError(f"images must be square, got {h}x{w}")
    channel_plan(h)
    return h, w, c


def normal_init(module: nn.Module, std: float = INIT_STD) -> None:
    """N(0, std) weights and zero biases on every conv and transposed conv."""
    for m in module.modules():
        if isinstance(m, nn.Conv2d | nn.ConvTranspose2d):
            nn.init.normal_(m.weight, 0.0, std)
            if m.bias is not None:
                nn.init.zeros_(m.bias)


def _deconv(cin: int, cout: int, bias: bool) -> nn.ConvTranspose2d:
    return nn.ConvTranspose2d(cin, cout, kernel_size=4, stride=2, padding=1, bias=bias)


class ConvEncoder(nn.Module):
    """Conv 4x4 / 2 down to 1x1; returns every conv's output (the last one is the code)."""

    def __init__(self, obs_shape: tuple[int, ...], base: int = BASE_CHANNELS) -> None:
        super().__init__()
        h, _, c = check_image_shape(obs_shape)
        self.obs_shape = (h, h, c)
        self.channels = channel_plan(h, base)
        self.convs = nn.ModuleList()
        cin = c
        for cout in self.channels:
            self.convs.append(nn.Conv2d(cin, cout, kernel_size=4, stride=2, padding=1))
            cin = cout
        self.out_dim = self.channels[-1]

    def forward(self, x: torch.Tensor) -> list[torch.Tensor]:
        """Scaled (B, C, H, W) -> activations, finest first; the last is (B, code, 1, 1)."""
        outs: list[torch.Tensor] = []
        for i, conv in enumerate(self.convs):
            x = conv(x if i == 0 else leaky(x))  # LeakyReLU before each conv but the first
            outs.append(x)
        return outs


def check_frames(obs_shape: tuple[int, int, int], states: torch.Tensor, who: str) -> None:
    """A clear message for a batch that is not (B, H, W, C) of this model's shape."""
    if tuple(states.shape[1:]) != obs_shape:
        h, w, c = obs_shape
        if states.dim() == 4 and tuple(states.shape[1:3]) == (h, w) and states.shape[3] != c:
            raise ValueError(
                f"{who} was built for a stack of {c} frame(s) but the observations stack "
                f"{states.shape[3]}: the frame stack of the data or environment does not match"
            )
        raise ValueError(
            f"{who} takes (B, {h}, {w}, {c}) observations (channels last, 0..255), "
            f"got {tuple(states.shape)}"
        )


@dataclass(frozen=True)
class PixelCode:
    """What the encoder hands the decoder: the bottleneck code and the U-Net skips."""

    code: torch.Tensor
    """(B, code_dim): the state code (bottleneck, flattened)."""
    skips: tuple[torch.Tensor, ...]
    """Encoder activations above the bottleneck, finest first: (B, c_i, H/2^(i+1), ...)."""


class PairDeconv(nn.Module):
    """A transposed conv on concat([a, b]) as two convs: a varies with z, b does not.

    ``a``: (Ba, Z, ca, h, w) with Ba = B or 1, ``b``: (B, cb, h, w) -> (B, Z, out, 2h, 2w).
    Linear in its input, so conv([a, b]) = conv_a(a) + conv_b(b); b's part is computed for
    B rows instead of B x Z.
    """

    def __init__(self, in_a: int, in_b: int, out: int) -> None:
        super().__init__()
        self.a = _deconv(in_a, out, bias=True)
        self.b = _deconv(in_b, out, bias=False)

    def forward(self, a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
        ba, z = a.shape[:2]
        ya = self.a(a.flatten(0, 1))
        ya = ya.view(ba, z, *ya.shape[1:])
        return ya + self.b(b)[:, None]


class PixelLatentModel(nn.Module):
    """pi(z|s) and the U-Net G(s, z) on one conv encoder; see the module docstring."""

    def __init__(
        self, obs_shape: tuple[int, ...], n_latents: int, base: int = BASE_CHANNELS
    ) -> None:
        super().__init__()
        if n_latents < 2:
            raise ValueError("a latent model needs at least 2 latent actions")
        self.encoder = ConvEncoder(obs_shape, base)
        self.obs_shape: tuple[int, int, int] = self.encoder.obs_shape  # (H, W, C)
        self.obs_dim = int(np.prod(self.obs_shape))
        self.n_latents = n_latents
        code = self.encoder.out_dim
        self.policy_head = nn.Linear(code, n_latents)
        self.z_embed = nn.Linear(n_latents, code)  # one-hot z -> code, as the vector model
        # Decoder layer j (from the bottleneck up) produces the channels of the encoder
        # activation it is concatenated with next, the last one the image's channels.
        enc = self.encoder.channels
        outs = [*enc[-2::-1], self.obs_shape[2]]
        self.decoder = nn.ModuleList([PairDeconv(code, code, outs[0])])  # [z, code] at 1x1
        for j in range(1, len(enc)):
            skip = enc[-1 - j]
            self.decoder.append(PairDeconv(outs[j - 1], skip, outs[j]))
        xavier_init(self)
        normal_init(self)

    def _features(self, x: torch.Tensor) -> PixelCode:
        outs = self.encoder(x)
        return PixelCode(code=outs[-1].flatten(1), skips=tuple(outs[:-1]))

    def encode_features(self, states: torch.Tensor) -> PixelCode:
        """Raw (B, H, W, C) observations -> code and skips."""
        check_frames(self.obs_shape, states, "PixelLatentModel")
        return self._features(scale_frames(states))

    def encode(self, states: torch.Tensor) -> torch.Tensor:
        """The state code (B, code_dim); the space of z*'s distances in remapping."""
        return self.encode_features(states).code

    def encode_scaled(self, frames: torch.Tensor) -> torch.Tensor:
        """The code of already scaled (B, C, H, W) frames, e.g. predicted next frames."""
        return self._features(frames).code

    def policy_logits(self, code: torch.Tensor) -> torch.Tensor:
        return self.policy_head(leaky(code))

    def predict_deltas(self, features: PixelCode) -> torch.Tensor:
        """G(s, z) for every z in one pass: -> (B, |Z|, C, H, W) delta images."""
        if not isinstance(features, PixelCode):
            raise TypeError(
                "PixelLatentModel.predict_deltas needs the encoder's skips: pass "
                "model.encode_features(states), not the bare code of model.encode"
            )
        code = features.code[:, :, None, None]  # (B, code, 1, 1)
        h_z = leaky(ModuleWeights(self).table("z_embed"))  # (|Z|, code): all one-hots
        x = self.decoder[0](h_z[None, :, :, None, None], leaky(code))  # (B, |Z|, c, 2, 2)
        for layer, skip in zip(self.decoder[1:], reversed(features.skips), strict=True):
            # U-Net: relu(concat(decoder, skip)) = concat(relu(decoder), relu(skip)).
            x = layer(F.relu(x), F.relu(skip))
        return x

    def forward(self, states: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Returns (policy logits (B, |Z|), predicted deltas (B, |Z|, C*H*W))."""
        features = self.encode_features(states)
        deltas = self.predict_deltas(features)
        return self.policy_logits(features.code), deltas.flatten(2)

    @torch.no_grad()
    def greedy_latent(self, states: torch.Tensor) -> torch.Tensor:
        """argmax_z pi(z|s)."""
        return self.policy_logits(self.encode(states)).argmax(dim=1)

    def latent_errors(self, states: torch.Tensor, next_states: torch.Tensor) -> torch.Tensor:
        """||code(s') - code(s + G(s, z))||^2 for every z: (B, |Z|), z* is the argmin.

        The reference takes z*'s distance in the encoder's code space for image states; the
        predicted next frame is clamped to the valid [-1, 1] range before it is encoded.
        """
        features = self.encode_features(states)
        b, z = states.shape[0], self.n_latents
        predicted = (scale_frames(states)[:, None] + self.predict_deltas(features)).clamp(-1, 1)
        codes = self.encode_scaled(predicted.flatten(0, 1)).view(b, z, -1)
        target = self.encode(next_states)
        return (codes - target[:, None]).pow(2).sum(dim=2)


class PixelActionRemapper(nn.Module):
    """ARN pi(a | s, z) on its own conv encoder; the head of the vector ARN."""

    def __init__(
        self, obs_shape: tuple[int, ...], n_latents: int, n_actions: int, base: int = BASE_CHANNELS
    ) -> None:
        super().__init__()
        self.n_latents = n_latents
        self.encoder = ConvEncoder(obs_shape, base)
        self.obs_shape = self.encoder.obs_shape
        code = self.encoder.out_dim
        self.z_embed = nn.Linear(n_latents, code)
        self.fc1 = nn.Linear(2 * code, 64)
        self.fc2 = nn.Linear(64, 32)
        self.out = nn.Linear(32, n_actions)
        self.head = ("fc1", "fc2", "out")
        xavier_init(self)
        normal_init(self)

    def forward(self, states: torch.Tensor, latents: torch.Tensor) -> torch.Tensor:
        """Action logits for raw observations (B, H, W, C) and integer latents (B,)."""
        check_frames(self.obs_shape, states, "PixelActionRemapper")
        code = self.encoder(scale_frames(states))[-1].flatten(1)
        return remap_head(ModuleWeights(self), self.head, self.n_latents, code, latents)


# ------------------------------------------------------------------------ choosing the model


def make_latent_model(obs_shape: tuple[int, ...], n_latents: int) -> LatentModel | PixelLatentModel:
    """The vector model for (d,) observations, the image model for (H, W, C)."""
    if len(obs_shape) == 1:
        return LatentModel(int(obs_shape[0]), n_latents)
    if len(obs_shape) == 3:
        return PixelLatentModel(obs_shape, n_latents)
    raise ValueError(f"observations of shape {obs_shape} are neither vectors (d,) nor images")


def make_action_remapper(
    obs_shape: tuple[int, ...], n_latents: int, n_actions: int
) -> ActionRemapper | PixelActionRemapper:
    """The ARN matching ``make_latent_model``."""
    if len(obs_shape) == 1:
        return ActionRemapper(int(obs_shape[0]), n_latents, n_actions)
    if len(obs_shape) == 3:
        return PixelActionRemapper(obs_shape, n_latents, n_actions)
    raise ValueError(f"observations of shape {obs_shape} are neither vectors (d,) nor images")


def check_model_fits(model: nn.Module, obs_shape: tuple[int, ...], where: str = "") -> None:
    """A clear message when a latent model or ARN cannot take these observations."""
    at = f" of {where}" if where else ""
    obs_shape = tuple(int(d) for d in obs_shape)
    if isinstance(model, PixelLatentModel | PixelActionRemapper):
        if len(obs_shape) != 3:
            raise ValueError(f"an image model cannot take the vector observations {obs_shape}{at}")
        if obs_shape[:2] == model.obs_shape[:2] and obs_shape[2] != model.obs_shape[2]:
            raise ValueError(
                f"the model was built for a stack of {model.obs_shape[2]} frame(s), the "
                f"observations{at} stack {obs_shape[2]}: the frame stacks do not match"
            )
        if obs_shape != model.obs_shape:
            raise ValueError(
                f"the model takes {model.obs_shape} images, the observations{at} are {obs_shape}"
            )
        return
    if len(obs_shape) != 1:
        raise ValueError(
            f"a vector {type(model).__name__} cannot take the image observations "
            f"{obs_shape}{at}: build the image model (ilpo.networks.pixel.make_latent_model)"
        )
    dim = getattr(model, "obs_dim", None)
    if dim is not None and dim != obs_shape[0]:
        raise ValueError(f"the model takes {dim}-d states, the observations{at} are {obs_shape}")


def latent_errors(
    model: LatentModel | PixelLatentModel, states: torch.Tensor, next_states: torch.Tensor
) -> torch.Tensor:
    """(B, |Z|) distances whose argmin is z* (remapping): state space for vectors, code space
    for images (reference, action remapping)."""
    if isinstance(model, PixelLatentModel):
        return model.latent_errors(states, next_states)
    predictions = model.predict_deltas(model.encode(states))  # (B, |Z|, D)
    return (next_states - states)[:, None].sub(predictions).pow(2).sum(dim=2)


# ------------------------------------------------------------------------ training batches


class PixelBatches:
    """Pixel transitions for training: uint8 frames stay uint8 (on ``device``), each batch is
    scaled on its own: 50,000 x 64 x 64 x 2 frames are 410 MB as uint8, 1.6 GB as float32."""

    def __init__(
        self, states: np.ndarray, next_states: np.ndarray, device: torch.device | str = "cpu"
    ) -> None:
        if states.dtype != np.uint8 or next_states.dtype != np.uint8:
            raise ValueError(f"pixel transitions must be uint8 frames, got {states.dtype}")
        self.states = torch.from_numpy(states).to(device)
        self.next_states = torch.from_numpy(next_states).to(device)

    def __len__(self) -> int:
        return int(self.states.shape[0])

    def batch(self, idx: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(raw uint8 states (B, H, W, C), delta targets (B, C*H*W) in the model's scale)."""
        idx = idx.to(self.states.device)
        s = self.states[idx]
        return s, delta_target(s, self.next_states[idx])


class VectorBatches:
    """The vector counterpart of ``PixelBatches`` (what ``ilpo.training.single.as_tensors``
    holds)."""

    def __init__(
        self, states: np.ndarray, next_states: np.ndarray, device: torch.device | str = "cpu"
    ) -> None:
        n = states.shape[0]
        self.states = torch.as_tensor(states, dtype=torch.float32).reshape(n, -1).to(device)
        nxt = torch.as_tensor(next_states, dtype=torch.float32).reshape(n, -1).to(device)
        self.deltas = nxt - self.states

    def __len__(self) -> int:
        return int(self.states.shape[0])

    def batch(self, idx: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        idx = idx.to(self.states.device)
        return self.states[idx], self.deltas[idx]


def transition_batches(
    states: np.ndarray, next_states: np.ndarray, device: torch.device | str = "cpu"
) -> PixelBatches | VectorBatches:
    """Batches for either kind of data: uint8 image frames stay uint8, vectors are float32."""
    if states.ndim == 4 and states.dtype == np.uint8:
        return PixelBatches(states, next_states, device)
    return VectorBatches(states, next_states, device)

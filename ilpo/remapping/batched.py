"""Batched action remapping: all remapping runs of several latent policies in one loop.

The paper's protocol remaps each latent policy 25 times (12 seeds x 25 = 300 runs of 1,000
environment steps plus greedy episodes). ``remap_batched`` runs all of them at once with the
algorithm of ``ilpo.remapping.single.remap_actions``, run for run:

- run (m, r) is sub-environment n = m * R + r of one vector environment
  (``ilpo.environments.vector``), reset
  with the run's seed, and its ARN is slice n of stacked weights (``ArnStack``), initialised as
  ``remap_actions`` initialises it (``torch.manual_seed(seed)`` then ``ActionRemapper(...)``);
- each run draws its exploration, random actions and replay batches from its own
  ``np.random.default_rng(seed)`` in the same order as ``remap_actions``, keeps its own replay
  buffer and its own Adam moments (Adam is per element, so per slice of a stacked tensor);
- the frozen latent models are stacked too (``LatentStack``): acting and z* labelling of all
  runs are a few batched matrix products, each run using its own model's pi and G;
- the greedy episodes (every ``eval_every`` steps, and the final ones) of all runs are stepped
  together, a mask keeping the finished episodes' returns fixed; their actions and the acting
  step's go through ``ilpo.native``'s compiled loop where it compiled (torch otherwise).

So a run's trajectory (actions, z* counts, return curve) is the one ``remap_actions`` produces with
the same seed, and its ARN weights agree up to float rounding: the stacked products (and the
fused Adam kernel) add in another order, which could only change a trajectory where an argmax
(action or z*) is a near tie. tests/test_remap_batched.py checks all of it. As in
``remap_actions``, each ARN's initialisation reseeds torch's global generator.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from typing import Self

import numpy as np
import torch
import torch.nn.functional as F

from ilpo import native
from ilpo.config import RemapConfig
from ilpo.environments.registry import env_info
from ilpo.environments.vector import make_vector_env
from ilpo.networks.vector import ActionRemapper, LatentModel, VectorEncoder, leaky
from ilpo.remapping.single import RemapResult, eval_episode_seed, final_episode_seed, freeze
from ilpo.training.callbacks import Callback, TrainingStopped
from ilpo.training.memory import retain_freed_memory
from ilpo.training.sinks import MetricsSink, NullSink

Device = torch.device | str
SLOPE = 0.2  # LeakyReLU's negative slope (ilpo.networks.vector.leaky)

NATIVE_MAX_ROWS = 2
"""Rows per network up to which ``ArnStack.greedy_actions`` uses the compiled loop: with more,
a batched matrix product reuses each weight matrix enough to be as fast. Measured on 150
MountainCar ARNs (compiled vs torch, ms): 1 row 1.9 vs 3.3, 2 rows 2.6 vs 4.2, then within
~15% either way (3 rows 4.2 vs 5.0, 4 rows 4.9 vs 4.2, 10 rows 6.2 vs 6.3)."""


def _leaky_(x: torch.Tensor) -> torch.Tensor:
    return F.leaky_relu_(x, SLOPE)


def _leaky_grad(grad: torch.Tensor, out: torch.Tensor) -> torch.Tensor:
    """Gradient through a LeakyReLU given its output (same sign as its input, slope > 0)."""
    return torch.ops.aten.leaky_relu_backward(grad, out, SLOPE, True)


class _Stack:
    """Per-member weights of several networks of one shape, stacked on dim 0 as (K, in, out)."""

    def __init__(self, size: int) -> None:
        self.size = size
        self.params: dict[str, torch.Tensor] = {}

    def _add_linear(
        self, name: str, weights: Sequence[torch.Tensor], biases: Sequence[torch.Tensor] | None,
        device: Device,
    ) -> None:  # fmt: skip
        """nn.Linear weights (out, in) -> (K, in, out) for ``baddbmm``; biases -> (K, 1, out)."""
        self.params[f"{name}.weight"] = torch.stack([w.detach().t() for w in weights]).to(device)
        if biases is not None:
            bias = torch.stack([b.detach() for b in biases])[:, None, :]
            self.params[f"{name}.bias"] = bias.to(device).contiguous()

    def _linear(self, x: torch.Tensor, name: str) -> torch.Tensor:
        return torch.baddbmm(self.params[f"{name}.bias"], x, self.params[f"{name}.weight"])

    def select(self, idx: torch.Tensor) -> Self:
        """The stack of members ``idx`` only (a copy, for the ones still acting)."""
        sub = copy.copy(self)
        sub.params = {name: p.detach()[idx] for name, p in self.params.items()}
        sub.size = len(idx)
        return sub


class LatentStack(_Stack):
    """M frozen latent models of one architecture, stacked: pi and G on (M, B, D) states."""

    def __init__(self, models: Sequence[LatentModel], device: Device = "cpu") -> None:
        super().__init__(len(models))
        for model in models:
            if not isinstance(model.encoder, VectorEncoder):
                raise ValueError("batched remapping needs vector-state latent models")
            freeze(model)  # as remap_actions does: the latent model is fixed from here on
        self.n_latents = models[0].n_latents
        for name in ("encoder.fc1", "encoder.fc2", "policy_head", "gen_fc2", "gen_out"):
            layers = [_linear(model, name) for model in models]
            self._add_linear(name, [x.weight for x in layers], [x.bias for x in layers], device)
        self._add_linear("gen_fc1.state", [m.gen_fc1.weight_a for m in models], None, device)
        with torch.no_grad():
            # G's z branch does not depend on the state: predict_deltas' h_z through gen_fc1's
            # z block (with its bias), for every z, once per model: (M, |Z|, 256).
            gen_z = []
            for m in models:
                h_z = leaky(m.z_embed.weight.t() + m.z_embed.bias)
                gen_z.append(F.linear(h_z, m.gen_fc1.weight_b, m.gen_fc1.bias))
            self.params["gen_fc1.z_rows"] = torch.stack(gen_z).to(device)

    @torch.no_grad()
    def encode(self, states: torch.Tensor) -> torch.Tensor:
        """(M, B, D) states -> (M, B, 256) codes (VectorEncoder)."""
        return self._linear(leaky(self._linear(states, "encoder.fc1")), "encoder.fc2")

    @torch.no_grad()
    def greedy(self, code: torch.Tensor) -> torch.Tensor:
        """argmax_z pi(z|s): (M, B)."""
        return self._linear(leaky(code), "policy_head").argmax(dim=-1)

    @torch.no_grad()
    def label(
        self, states: torch.Tensor, next_states: torch.Tensor, code: torch.Tensor
    ) -> torch.Tensor:
        """z* = argmin_z ||s' - (s + G(s, z))||_2 for (M, B) transitions (as ``label_latent``)."""
        m, b, _ = code.shape
        h = torch.bmm(leaky(code), self.params["gen_fc1.state.weight"])[:, :, None, :]
        h = leaky(h + self.params["gen_fc1.z_rows"][:, None])  # (M, B, |Z|, 256)
        h = leaky(self._linear(h.reshape(m, b * self.n_latents, -1), "gen_fc2"))
        deltas = self._linear(h, "gen_out").reshape(m, b, self.n_latents, -1)
        errors = (next_states - states)[:, :, None, :].sub(deltas).pow(2).sum(dim=-1)
        return errors.argmin(dim=-1)


class ArnStack(_Stack):
    """N action remapping networks of one shape as stacked leaf tensors (N, in, out).

    ``__call__`` computes each ``ActionRemapper.forward``; its z branch is evaluated once per
    latent instead of once per row (a one-hot through ``z_embed`` selects a weight column), so
    the z block of ``fc1`` becomes an (N, |Z|, 64) table that the one-hot rows pick from.
    """

    _LAYERS = ("encoder.fc1", "encoder.fc2", "z_embed", "fc2", "out")

    def __init__(
        self, arns: Sequence[ActionRemapper], device: Device = "cpu", trainable: bool = False
    ) -> None:
        super().__init__(len(arns))
        self.n_latents = arns[0].n_latents
        for name in self._LAYERS:
            layers = [_linear(arn, name) for arn in arns]
            self._add_linear(name, [x.weight for x in layers], [x.bias for x in layers], device)
        code = arns[0].encoder.out_dim
        fc1 = [arn.fc1.weight for arn in arns]  # (64, 2 * code): [state block | z block]
        self._add_linear("fc1", [w[:, :code] for w in fc1], [arn.fc1.bias for arn in arns], device)
        self._add_linear("fc1.z", [w[:, code:] for w in fc1], None, device)
        for p in self.params.values():
            p.requires_grad_(trainable)

    def parameters(self) -> list[torch.Tensor]:
        return list(self.params.values())

    def z_table(self) -> torch.Tensor:
        """fc1's z block applied to embed(z) for every z: (N, |Z|, 64)."""
        h_z = leaky(self.params["z_embed.weight"] + self.params["z_embed.bias"])  # (N, |Z|, 256)
        return torch.bmm(h_z, self.params["fc1.z.weight"])

    def __call__(
        self, states: torch.Tensor, latents: torch.Tensor, z_table: torch.Tensor | None = None
    ) -> torch.Tensor:
        """Action logits (N, B, n_actions) for states (N, B, D) and integer latents (N, B).

        ``z_table``: this stack's ``z_table()``, computed once while the weights do not change.
        """
        h_state = leaky(self._linear(leaky(self._linear(states, "encoder.fc1")), "encoder.fc2"))
        if z_table is None:
            z_table = self.z_table()
        one_hot = F.one_hot(latents, self.n_latents).to(states.dtype)
        x = torch.baddbmm(self._linear(h_state, "fc1"), one_hot, z_table)
        return self._linear(leaky(self._linear(leaky(x), "fc2")), "out")

    @torch.no_grad()
    def greedy_actions(
        self, states: torch.Tensor, latents: torch.Tensor, z_table: torch.Tensor | None = None
    ) -> torch.Tensor:
        """argmax_a of ``__call__``: (N, B) actions. A few rows per network on the CPU go through
        ``ilpo.native``'s loop (each weight matrix read once, no packing), where it compiled."""
        if states.shape[1] <= NATIVE_MAX_ROWS and native.takes(states, *self.params.values()):
            return native.arn_greedy(self.params, states, latents, z_table)
        return self(states, latents, z_table).argmax(dim=-1)

    @torch.no_grad()
    def loss_and_grads(
        self, states: torch.Tensor, actions: torch.Tensor, latents: torch.Tensor
    ) -> torch.Tensor:
        """Each run's mean cross-entropy of pi(a | s, z) on its batch, (N,); its gradient
        (of the sum over runs: each run's own) is written into the parameters' ``.grad``.

        ``__call__`` and autograd's backward of it, by hand: the gradient buffers are kept
        from step to step (300 ARNs' weight gradients are ~80 MB: freshly allocated, they
        page-fault on every step) and only each layer's output is kept (a LeakyReLU's output
        has the sign of its input). Same arithmetic; sums may add in another order. On the CPU
        ``ilpo.native``'s loop computes it, where it compiled (network by network in cache).
        """
        p, g = self.params, self._grad_buffers()
        if native.takes(states, *p.values()):
            return native.arn_loss_grads(p, g, states, actions, latents)
        batch = latents.shape[1]
        a1 = _leaky_(torch.baddbmm(p["encoder.fc1.bias"], states, p["encoder.fc1.weight"]))
        hs = _leaky_(torch.baddbmm(p["encoder.fc2.bias"], a1, p["encoder.fc2.weight"]))
        hz = _leaky_(p["z_embed.weight"] + p["z_embed.bias"])  # (N, |Z|, 256)
        z_table = torch.bmm(hz, p["fc1.z.weight"])
        one_hot = F.one_hot(latents, self.n_latents).to(states.dtype)
        u = torch.baddbmm(torch.baddbmm(p["fc1.bias"], hs, p["fc1.weight"]), one_hot, z_table)
        u = _leaky_(u)
        v = _leaky_(torch.baddbmm(p["fc2.bias"], u, p["fc2.weight"]))
        log_p = torch.baddbmm(p["out.bias"], v, p["out.weight"]).log_softmax(dim=-1)
        target = actions[..., None]
        losses = -log_p.gather(-1, target)[..., 0].mean(dim=1)  # cross-entropy, batch mean
        # d(mean CE)/d logits = (softmax - one_hot(a)) / B
        d = log_p.exp_().scatter_add_(-1, target, torch.full_like(target, -1, dtype=log_p.dtype))
        d.div_(batch)
        torch.bmm(v.transpose(1, 2), d, out=g["out.weight"])
        torch.sum(d, dim=1, keepdim=True, out=g["out.bias"])
        d = _leaky_grad(torch.bmm(d, p["out.weight"].transpose(1, 2)), v)
        d = self._layer_backward(d, u, "fc2", g)
        torch.bmm(hs.transpose(1, 2), d, out=g["fc1.weight"])
        torch.sum(d, dim=1, keepdim=True, out=g["fc1.bias"])
        d_table = torch.bmm(one_hot.transpose(1, 2), d)  # (N, |Z|, 64)
        torch.bmm(hz.transpose(1, 2), d_table, out=g["fc1.z.weight"])
        d_hz = _leaky_grad(torch.bmm(d_table, p["fc1.z.weight"].transpose(1, 2)), hz)
        g["z_embed.weight"].copy_(d_hz)
        torch.sum(d_hz, dim=1, keepdim=True, out=g["z_embed.bias"])
        d = _leaky_grad(torch.bmm(d, p["fc1.weight"].transpose(1, 2)), hs)
        d = self._layer_backward(d, a1, "encoder.fc2", g)
        torch.bmm(states.transpose(1, 2), d, out=g["encoder.fc1.weight"])
        torch.sum(d, dim=1, keepdim=True, out=g["encoder.fc1.bias"])
        return losses

    def _layer_backward(
        self, d: torch.Tensor, x: torch.Tensor, layer: str, g: dict[str, torch.Tensor]
    ) -> torch.Tensor:
        """``x @ W + b`` seen from its output gradient ``d``, where ``x`` is a LeakyReLU's
        output: writes W's and b's gradients into the kept buffers ``g`` and returns the
        gradient before that LeakyReLU."""
        torch.bmm(x.transpose(1, 2), d, out=g[f"{layer}.weight"])
        torch.sum(d, dim=1, keepdim=True, out=g[f"{layer}.bias"])
        weight = self.params[f"{layer}.weight"]
        return _leaky_grad(torch.bmm(d, weight.transpose(1, 2)), x)

    def _grad_buffers(self) -> dict[str, torch.Tensor]:
        for t in self.params.values():
            if t.grad is None:
                t.grad = torch.empty_like(t)
        return {name: t.grad for name, t in self.params.items()}  # type: ignore[misc]

    @torch.no_grad()
    def copy_to(self, arns: Sequence[ActionRemapper]) -> None:
        """Writes member n back into ``arns[n]`` (ordinary, unstacked modules)."""
        p = {name: t.detach().cpu() for name, t in self.params.items()}
        for n, arn in enumerate(arns):
            for name in self._LAYERS:
                _linear(arn, name).weight.copy_(p[f"{name}.weight"][n].t())
                _linear(arn, name).bias.copy_(p[f"{name}.bias"][n, 0])
            arn.fc1.weight.copy_(torch.cat([p["fc1.weight"][n].t(), p["fc1.z.weight"][n].t()], 1))
            arn.fc1.bias.copy_(p["fc1.bias"][n, 0])


GREEDY_CHUNK_BYTES = 48 * 2**20
"""Most ARN weight bytes whose greedy episodes are stepped together. Each greedy step reads
every acting ARN's weights for one row each: 300 ARNs (83 MB) do not fit the cache and come
from DRAM at every step, while 150 (41 MB) stay in it from step to step. Measured on this
machine (12 x 25 MountainCar ARNs): two chunks of 150 take 0.7 of the time of one batch of 300."""


@torch.no_grad()
def greedy_episodes(
    env_id: str, latents: LatentStack, arns: ArnStack, seeds: Sequence[int], device: Device = "cpu"
) -> np.ndarray:
    """One greedy episode per seed, all at once: a = argmax_a ARN(s, argmax_z pi(z|s)).

    ``seeds`` are ordered model by model, ARN by ARN (K = len(seeds) / arns.size episodes per ARN;
    ARN n = m * R + r belongs to model m). Episode i is reset with ``seeds[i]`` as
    ``run_episodes`` resets it. The models are taken a chunk at a time (``GREEDY_CHUNK_BYTES``);
    episodes are independent, so a chunk's returns are the ones of the whole batch.
    """
    per_model = arns.size // latents.size
    model_bytes = per_model * sum(p[0].numel() * p.element_size() for p in arns.params.values())
    chunk = max(1, GREEDY_CHUNK_BYTES // model_bytes)
    if chunk >= latents.size or torch.device(device).type != "cpu":  # a CPU cache's concern
        return _greedy_chunk(env_id, latents, arns, seeds, device)
    rows = len(seeds) // latents.size  # episodes per model
    returns = []
    for first in range(0, latents.size, chunk):
        models = torch.arange(first, min(first + chunk, latents.size), device=device)
        nets = torch.arange(first * per_model, (first + len(models)) * per_model, device=device)
        part = seeds[first * rows : (first + len(models)) * rows]
        returns.append(
            _greedy_chunk(env_id, latents.select(models), arns.select(nets), part, device)
        )
    return np.concatenate(returns)


def _greedy_chunk(
    env_id: str, latents: LatentStack, arns: ArnStack, seeds: Sequence[int], device: Device
) -> np.ndarray:
    """``greedy_episodes`` of one chunk. Finished episodes keep their return while the others go
    on (their sub-environments autoreset, their steps are ignored); once half the networks have
    no episode left, the stacks shrink to the others, so a few long episodes do not cost full
    batches."""
    n_rows, per_arn = len(seeds), len(seeds) // arns.size
    per_model = n_rows // latents.size
    env = make_vector_env(env_id, n_rows)
    try:
        # gymnasium types VectorEnv.reset's seed as one int; its vector envs take one per copy
        obs, _ = env.reset(seed=list(seeds))  # type: ignore[arg-type]
        returns = np.zeros(n_rows)
        running = np.ones(n_rows, dtype=bool)
        # The members still acting; each stack shrinks once half of its members are done.
        models = torch.arange(latents.size, device=device)
        nets = torch.arange(arns.size, device=device)
        lat, net, z_table = latents, arns, arns.z_table()  # the ARNs are fixed here
        while running.any():
            alive = torch.as_tensor(running.reshape(arns.size, per_arn).any(axis=1), device=device)
            if int(alive[nets].sum()) <= len(nets) // 2:
                z_table, nets = z_table[alive[nets]], nets[alive[nets]]
                net = arns.select(nets)
                models = torch.unique(nets // (arns.size // latents.size))
                lat = latents.select(models)
            states = torch.as_tensor(obs, dtype=torch.float32, device=device).reshape(n_rows, -1)
            z = torch.zeros((latents.size, per_model), dtype=torch.int64, device=device)
            z[models] = lat.greedy(lat.encode(states.view(latents.size, per_model, -1)[models]))
            by_net = states.view(arns.size, per_arn, -1)[nets]
            actions = torch.zeros((arns.size, per_arn), dtype=torch.int64, device=device)
            actions[nets] = net.greedy_actions(by_net, z.view(arns.size, per_arn)[nets], z_table)
            obs, rewards, terminated, truncated, _ = env.step(actions.reshape(n_rows).cpu().numpy())
            returns[running] += rewards[running]
            running &= ~(terminated | truncated)
    finally:
        env.close()
    return returns


def _architecture_groups(
    models: Sequence[LatentModel], seeds: Sequence[Sequence[int]]
) -> list[list[int]]:
    """Indices of the models that can share one stack: same layer shapes, same number of runs."""
    groups: dict[tuple, list[int]] = {}
    for m, model in enumerate(models):
        shapes = tuple((name, tuple(p.shape)) for name, p in model.named_parameters())
        groups.setdefault((shapes, len(seeds[m])), []).append(m)
    return list(groups.values())


def _check_callbacks(callbacks: Sequence[Callback], phase: str, step: int, total: int) -> None:
    """Every callback sees the step; if any asks to stop, all runs of the batch stop."""
    if not all([cb.on_step(phase, step, total) for cb in callbacks]):
        raise TrainingStopped(f"stopped by callback during {phase} at step {step}")


def _check_inputs(
    models: Sequence[LatentModel], seeds: Sequence[Sequence[int]], *lists: Sequence | None
) -> None:
    if len(seeds) != len(models):
        raise ValueError(f"{len(seeds)} seed lists for {len(models)} latent models")
    if any(len(row) == 0 for row in seeds):
        raise ValueError("every latent model needs at least one remapping seed")
    for values in lists:
        if values is not None and len(values) != len(models):
            raise ValueError(
                f"{len(values)} entries (sinks, callbacks or ARNs) for {len(models)} models"
            )


def remap_batched(
    models: list[LatentModel],
    env_id: str,
    config: RemapConfig,
    seeds: list[list[int]],
    *,
    sinks: list[MetricsSink] | None = None,
    callbacks: list[Callback] | None = None,
    log_every: int = 20,
    device: Device = "cpu",
) -> list[list[RemapResult]]:
    """``remap_actions`` for every (model m, seed ``seeds[m][r]``) at once: results[m][r].

    Sink m receives the metrics of model m's first run, as ``remap_actions`` writes them.
    Callback m sees one ``remap`` phase of ``config.steps`` steps (its runs advance together);
    if any callback asks to stop, the whole batch raises ``TrainingStopped``. The returned ARNs
    are ordinary CPU ``ActionRemapper`` modules. Models of different shapes (|Z|) or run counts
    are remapped group after group.
    """
    _check_inputs(models, seeds, sinks, callbacks)
    sinks = sinks or [NullSink() for _ in models]
    callbacks = callbacks or [Callback() for _ in models]
    results: list[list[RemapResult]] = [[] for _ in models]
    for group in _architecture_groups(models, seeds):
        out = _remap_group(
            [models[m] for m in group], env_id, config, [seeds[m] for m in group],
            [sinks[m] for m in group], [callbacks[m] for m in group], log_every, device,
        )  # fmt: skip
        for m, runs in zip(group, out, strict=True):
            results[m] = runs
    return results


class _Replay:
    """One (s, a, z*) ring buffer per run, all filled in step (same size for every run)."""

    def __init__(self, runs: int, capacity: int, obs_dim: int, device: Device) -> None:
        self.capacity, self.size = capacity, 0
        self.rows = torch.arange(runs, device=device)[:, None]
        self.s = torch.zeros((runs, capacity, obs_dim), device=device)
        self.a = torch.zeros((runs, capacity), dtype=torch.int64, device=device)
        self.z = torch.zeros((runs, capacity), dtype=torch.int64, device=device)

    def add(self, step: int, s: torch.Tensor, a: torch.Tensor, z: torch.Tensor) -> None:
        slot = (step - 1) % self.capacity  # as remap_actions: step 1 writes slot 0
        self.s[:, slot], self.a[:, slot], self.z[:, slot] = s, a, z
        self.size = min(self.size + 1, self.capacity)

    def sample(self, idx: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """idx (runs, B): each run's own batch from its own buffer."""
        return self.s[self.rows, idx], self.a[self.rows, idx], self.z[self.rows, idx]


def _new_arns(
    seeds: Sequence[int], obs_dim: int, n_latents: int, n_actions: int
) -> list[ActionRemapper]:
    arns = []
    for seed in seeds:
        torch.manual_seed(seed)  # the ARN's initialisation belongs to its run, as in remap_actions
        arns.append(ActionRemapper(obs_dim, n_latents, n_actions))
    return arns


def _explore(
    rngs: Sequence[np.random.Generator], epsilon: float, n_actions: int
) -> tuple[np.ndarray, np.ndarray]:
    """Each run's epsilon draw and, where it explores, its random action (remap_actions' order)."""
    explore = np.zeros(len(rngs), dtype=bool)
    random_action = np.zeros(len(rngs), dtype=np.int64)
    for n, rng in enumerate(rngs):
        explore[n] = rng.random() < epsilon
        if explore[n]:
            random_action[n] = rng.integers(n_actions)
    return explore, random_action


def _arn_update(
    arns: ArnStack,
    optimizer: torch.optim.Optimizer,
    replay: _Replay,
    rngs: Sequence[np.random.Generator],
    batch_size: int,
) -> np.ndarray:
    """One Adam step of every ARN on its own replay batch; returns each run's loss."""
    idx = np.stack([rng.integers(replay.size, size=batch_size) for rng in rngs])
    states, actions, latents = replay.sample(torch.as_tensor(idx, device=replay.rows.device))
    # cross-entropy of pi(a | s, z*) on the real action; the gradient of the sum over runs
    # (each run's own) is written into the ARNs' .grad, where Adam reads it
    losses = arns.loss_and_grads(states, actions, latents)
    optimizer.step()
    return losses.cpu().numpy()


def _window_point(
    window_z: np.ndarray, window_loss: list[float], step: int, steps: int
) -> dict[str, float]:
    """remap_actions' metrics point for one run's last ``log_every`` steps."""
    point = {f"remap/zstar/{z}": c / window_z.sum() for z, c in enumerate(window_z)}
    if window_loss:
        point["remap/loss"] = float(np.mean(window_loss))
    point["remap/progress"] = step / steps
    return point


def _remap_group(
    models: list[LatentModel],
    env_id: str,
    config: RemapConfig,
    seeds: list[list[int]],
    sinks: list[MetricsSink],
    callbacks: list[Callback],
    log_every: int,
    device: Device,
) -> list[list[RemapResult]]:
    """The loop of ``remap_actions`` for M models x R seeds of one architecture."""
    retain_freed_memory()  # the stacked tensors would page-fault in again every step
    info = env_info(env_id)
    obs_dim, n_latents = int(np.prod(info.obs_shape)), models[0].n_latents
    n_models, repeats = len(models), len(seeds[0])
    run_seeds = [seed for row in seeds for seed in row]  # run n = m * repeats + r
    runs = len(run_seeds)
    streamed = {m * repeats: sinks[m] for m in range(n_models)}  # the first run of each model

    latents = LatentStack(models, device)
    arn_list = _new_arns(run_seeds, obs_dim, n_latents, info.n_actions)
    arns = ArnStack(arn_list, device, trainable=True)
    fused = torch.device(device).type in ("cpu", "cuda")  # one kernel over the stacked tensors
    optimizer = torch.optim.Adam(arns.parameters(), lr=config.lr, fused=fused)
    rngs = [np.random.default_rng(seed) for seed in run_seeds]
    replay = _Replay(runs, min(config.replay_size, max(config.steps, 1)), obs_dim, device)

    zstar_counts = np.zeros((runs, n_latents), dtype=np.int64)
    window_z = np.zeros((runs, n_latents), dtype=np.int64)
    window_loss: list[np.ndarray] = []
    curves: list[list[tuple[int, float]]] = [[] for _ in range(runs)]
    train_returns: list[list[float]] = [[] for _ in range(runs)]
    episode_return = np.zeros(runs)

    def as_states(obs: np.ndarray) -> torch.Tensor:
        return torch.as_tensor(obs, dtype=torch.float32, device=device).reshape(runs, obs_dim)

    def evaluate(step: int) -> None:
        returns = greedy_episodes(
            env_id, latents, arns, [eval_episode_seed(s, step) for s in run_seeds], device
        )
        for n, ret in enumerate(returns):
            curves[n].append((step, float(ret)))
        for n, sink in streamed.items():
            sink.write(step, {"eval/return": float(returns[n])})

    for cb in callbacks:
        cb.on_phase_start("remap", config.steps)
    env = make_vector_env(env_id, runs)
    obs, _ = env.reset(seed=run_seeds)  # type: ignore[arg-type]  # one seed per copy
    evaluate(0)
    try:
        for step in range(1, config.steps + 1):
            s = as_states(obs)
            explore, random_action = _explore(rngs, config.epsilon, info.n_actions)
            code = latents.encode(s.view(n_models, repeats, obs_dim))
            with torch.no_grad():
                z = latents.greedy(code).view(runs, 1)
                greedy = arns.greedy_actions(s[:, None], z).view(runs).cpu().numpy()
            actions = np.where(explore, random_action, greedy)
            next_obs, rewards, terminated, truncated, env_out = env.step(actions)
            done = terminated | truncated
            reached = next_obs.copy()  # s' of this transition: the final observation where reset
            for n in np.flatnonzero(done).tolist():
                reached[n] = env_out["final_obs"][n]
            s_next = as_states(reached).view(n_models, repeats, obs_dim)
            z_star = latents.label(s.view(n_models, repeats, obs_dim), s_next, code).view(runs)
            replay.add(step, s, torch.as_tensor(actions, device=device), z_star)
            z_np = z_star.cpu().numpy()
            zstar_counts[np.arange(runs), z_np] += 1
            window_z[np.arange(runs), z_np] += 1

            if replay.size >= config.batch_size:
                window_loss.append(_arn_update(arns, optimizer, replay, rngs, config.batch_size))

            episode_return += rewards
            for n in np.flatnonzero(done).tolist():
                train_returns[n].append(float(episode_return[n]))
                if n in streamed:
                    streamed[n].write(step, {"remap/episode_return": float(episode_return[n])})
                episode_return[n] = 0.0
            obs = next_obs

            if step % log_every == 0 or step == config.steps:
                for n, sink in streamed.items():
                    losses = [float(w[n]) for w in window_loss]
                    sink.write(step, _window_point(window_z[n], losses, step, config.steps))
                window_z[:] = 0
                window_loss.clear()
            if step % config.eval_every == 0:
                evaluate(step)
            _check_callbacks(callbacks, "remap", step, config.steps)
    finally:
        env.close()
    for cb in callbacks:
        cb.on_phase_end("remap")

    arns.copy_to(arn_list)
    results = []
    for n, arn in enumerate(arn_list):
        arn.eval()
        results.append(RemapResult(arn, curves[n], zstar_counts[n].tolist(), train_returns[n]))
    return [results[m * repeats : (m + 1) * repeats] for m in range(n_models)]


def final_evaluation_batched(
    models: list[LatentModel],
    arns: list[list[ActionRemapper]],
    env_id: str,
    episodes: int,
    *,
    seeds: list[list[int]],
    callbacks: list[Callback] | None = None,
    device: Device = "cpu",
) -> list[list[list[float]]]:
    """``final_evaluation`` of every (model m, ARN ``arns[m][r]`` of seed ``seeds[m][r]``) at once.

    Returns returns[m][r][k], the greedy return of final episode k, reset with the seed
    ``final_evaluation`` uses. Callback m sees one ``eval`` phase of ``episodes`` steps.
    """
    retain_freed_memory()
    _check_inputs(models, seeds, arns, callbacks)
    if any(len(a) != len(s) for a, s in zip(arns, seeds, strict=True)):
        raise ValueError("one ARN per remapping seed")
    callbacks = callbacks or [Callback() for _ in models]
    for cb in callbacks:
        cb.on_phase_start("eval", episodes)
    returns: list[list[list[float]]] = [[] for _ in models]
    for group in _architecture_groups(models, seeds):
        run_seeds = [seed for m in group for seed in seeds[m]]
        stack = ArnStack([arn for m in group for arn in arns[m]], device)
        episode_seeds = [final_episode_seed(seed, k) for seed in run_seeds for k in range(episodes)]
        flat = greedy_episodes(
            env_id, LatentStack([models[m] for m in group], device), stack, episode_seeds, device
        )
        per_run = flat.reshape(len(run_seeds), episodes).tolist()
        for m in group:
            returns[m], per_run = per_run[: len(seeds[m])], per_run[len(seeds[m]) :]
    _check_callbacks(callbacks, "eval", episodes, episodes)
    for cb in callbacks:
        cb.on_phase_end("eval")
    return returns


def _linear(module: torch.nn.Module, name: str) -> torch.nn.Linear:
    """The linear layer ``name`` of ``module`` (every stacked layer is one)."""
    layer = module.get_submodule(name)
    assert isinstance(layer, torch.nn.Linear), name
    return layer

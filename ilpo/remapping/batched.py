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
  step's go through ``ilpo.native``'s compiled loop where it compiled and knows the
  architecture (torch otherwise).

So a run's trajectory (actions, z* counts, return curve) is the one ``remap_actions`` produces with
the same seed, and its ARN weights agree up to float rounding: the stacked products (and the
fused Adam kernel) add in another order, which could only change a trajectory where an argmax
(action or z*) is a near tie. tests/test_remap_batched.py checks all of it. As in
``remap_actions``, each ARN's initialisation reseeds torch's global generator.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
import torch.nn.functional as F

from ilpo import native
from ilpo.config import RemapConfig
from ilpo.environments.observation import ObservationMap
from ilpo.environments.registry import env_info
from ilpo.environments.vector import make_vector_env
from ilpo.networks.stacked import Stack, StackedWeights
from ilpo.networks.vector import ActionRemapper, LatentModel
from ilpo.remapping.single import (
    RemapResult,
    eval_episode_seed,
    final_episode_seed,
    freeze,
    restart_seed,
    vector_arn,
    window_point,
)
from ilpo.training.adam import Adam
from ilpo.training.callbacks import Callback, TrainingStopped
from ilpo.training.memory import retain_freed_memory
from ilpo.training.sinks import MetricsSink, NullSink

Device = torch.device | str


class LatentStack(Stack[LatentModel]):
    """M frozen latent models of one architecture, stacked: pi and G on (M, B, D) states,
    through ``LatentModel``'s own forward pass (``ilpo.networks.stacked``), or
    ``ilpo.native``'s compiled loop where it knows the architecture."""

    def __init__(self, models: Sequence[LatentModel], device: Device = "cpu") -> None:
        for model in models:
            if type(model) is not LatentModel:  # the stacked pass is LatentModel's own
                raise ValueError("batched remapping needs vector-state latent models (plain)")
            freeze(model)  # as remap_actions does: the latent model is fixed from here on
        super().__init__(models, device)
        self.n_latents = models[0].n_latents
        self.native = native.knows_latent_model(models[0])

    @torch.no_grad()
    def greedy(self, states: torch.Tensor) -> torch.Tensor:
        """argmax_z pi(z|s) for (M, B, D) states: (M, B)."""
        t, w = self.template, self.weights
        return t.policy_logits(t.encode(states, w), w).argmax(dim=-1)

    @torch.no_grad()
    def __call__(self, states: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Policy logits (M, B, |Z|) and predicted deltas (M, B, |Z|, D) for (M, B, D) states."""
        params = self.parameters()
        if self.native and native.takes(states, *params):
            return native.latent_forward(params, states)
        t, w = self.template, self.weights
        code = t.encode(states, w)
        return t.policy_logits(code, w), t.predict_deltas(code, w)

    @staticmethod
    def label(
        states: torch.Tensor, next_states: torch.Tensor, deltas: torch.Tensor
    ) -> torch.Tensor:
        """z* = argmin_z ||s' - (s + G(s, z))||_2 for (M, B) transitions (as ``label_latent``),
        from the predicted ``deltas`` of ``__call__``."""
        errors = (next_states - states)[:, :, None, :].sub(deltas).pow(2).sum(dim=-1)
        return errors.argmin(dim=-1)


class ArnStack(Stack[ActionRemapper]):
    """N action remapping networks of one architecture as stacked tensors (N, in, out),
    through ``ActionRemapper``'s own forward pass (``ilpo.networks.stacked``), or
    ``ilpo.native``'s compiled loops where they know the architecture."""

    def __init__(
        self, arns: Sequence[ActionRemapper], device: Device = "cpu", trainable: bool = False
    ) -> None:
        super().__init__(arns, device, trainable)
        self.n_latents = arns[0].n_latents
        self.native = native.knows_arn(arns[0])

    def z_table(self) -> torch.Tensor:
        """fc1's z block applied to embed(z) for every z: (N, |Z|, fc1's width)."""
        return self.template.z_table(self.weights)

    def __call__(self, states: torch.Tensor, latents: torch.Tensor) -> torch.Tensor:
        """Action logits (N, B, n_actions) for states (N, B, D) and integer latents (N, B)."""
        return self.template(states, latents, self.weights)

    @torch.no_grad()
    def greedy_actions(
        self, states: torch.Tensor, latents: torch.Tensor, z_table: torch.Tensor | None = None
    ) -> torch.Tensor:
        """argmax_a of ``__call__``: (N, B) actions. On the CPU through ``ilpo.native``'s loop
        (each weight matrix read once for all rows, no packing), where it takes the pass;
        ``z_table``: this stack's ``z_table()``, which that loop can look rows up in while the
        weights stay fixed."""
        if self.native and native.takes(states, *self.params.values()):
            return native.arn_greedy(self.params, states, latents, z_table)
        return self(states, latents).argmax(dim=-1)

    def loss_and_grads(
        self, states: torch.Tensor, actions: torch.Tensor, latents: torch.Tensor
    ) -> torch.Tensor:
        """Each run's mean cross-entropy of pi(a | s, z) on its batch, (N,); its gradient
        (of the sum over runs: each run's own) is written into the parameters' ``.grad``.

        The gradient buffers are kept from step to step (300 ARNs' weight gradients are
        ~80 MB: freshly allocated, they page-fault on every step). On the CPU ``ilpo.native``'s
        loop computes it, network by network in cache, where it takes the pass; else autograd.
        """
        grads = self._grad_buffers()
        if self.native and native.takes(states, *self.params.values()):
            return native.arn_loss_grads(self.params, grads, states, actions, latents)
        with torch.enable_grad():
            leaves = {name: p.detach().requires_grad_(True) for name, p in self.params.items()}
            logits = self.template(states, latents, StackedWeights(leaves))
            losses = F.cross_entropy(logits.transpose(1, 2), actions, reduction="none").mean(1)
            found = torch.autograd.grad(losses.sum(), list(leaves.values()))
        for buffer, grad in zip(grads.values(), found, strict=True):
            buffer.copy_(grad)
        return losses.detach()

    def _grad_buffers(self) -> dict[str, torch.Tensor]:
        grads: dict[str, torch.Tensor] = {}
        for name, t in self.params.items():
            if t.grad is None:
                t.grad = torch.empty_like(t)
            grads[name] = t.grad
        return grads


GREEDY_CHUNK_BYTES = 48 * 2**20
"""Most ARN weight bytes whose greedy episodes are stepped together. Each greedy step reads
every acting ARN's weights for one row each: 300 ARNs (83 MB) do not fit the cache and come
from DRAM at every step, while 150 (41 MB) stay in it from step to step. Measured on this
machine (12 x 25 MountainCar ARNs): two chunks of 150 take 0.7 of the time of one batch of 300."""


@torch.no_grad()
def greedy_episodes(
    env_id: str,
    latents: LatentStack,
    arns: ArnStack,
    seeds: Sequence[int],
    device: Device = "cpu",
    observation: ObservationMap | None = None,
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
        return _greedy_chunk(env_id, latents, arns, seeds, device, observation)
    rows = len(seeds) // latents.size  # episodes per model
    returns = []
    for first in range(0, latents.size, chunk):
        models = torch.arange(first, min(first + chunk, latents.size), device=device)
        nets = torch.arange(first * per_model, (first + len(models)) * per_model, device=device)
        part = seeds[first * rows : (first + len(models)) * rows]
        returns.append(
            _greedy_chunk(
                env_id, latents.select(models), arns.select(nets), part, device, observation
            )
        )
    return np.concatenate(returns)


def _greedy_chunk(
    env_id: str,
    latents: LatentStack,
    arns: ArnStack,
    seeds: Sequence[int],
    device: Device,
    observation: ObservationMap | None = None,
) -> np.ndarray:
    """``greedy_episodes`` of one chunk. Finished episodes keep their return while the others go
    on (their sub-environments autoreset, their steps are ignored); once half the networks have
    no episode left, the stacks shrink to the others, so a few long episodes do not cost full
    batches."""
    n_rows, per_arn = len(seeds), len(seeds) // arns.size
    per_model = n_rows // latents.size
    env = make_vector_env(env_id, n_rows, observation)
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
            z[models] = lat.greedy(states.view(latents.size, per_model, -1)[models])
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
    observation: ObservationMap | None = None,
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
            observation,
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
    seeds: Sequence[int], obs_dim: int, n_latents: int, n_actions: int, config: RemapConfig
) -> list[ActionRemapper]:
    arns = []
    for seed in seeds:
        torch.manual_seed(seed)  # the ARN's initialisation belongs to its run, as in remap_actions
        arns.append(vector_arn(obs_dim, n_latents, n_actions, config))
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
    optimizer: Adam,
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


def _remap_group(
    models: list[LatentModel],
    env_id: str,
    config: RemapConfig,
    seeds: list[list[int]],
    sinks: list[MetricsSink],
    callbacks: list[Callback],
    log_every: int,
    device: Device,
    observation: ObservationMap | None = None,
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
    arn_list = _new_arns(run_seeds, obs_dim, n_latents, info.n_actions, config)
    arns = ArnStack(arn_list, device, trainable=True)
    fused = torch.device(device).type in ("cpu", "cuda")  # one kernel over the stacked tensors
    optimizer = Adam(arns.parameters(), lr=config.lr, fused=fused)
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
        eval_seeds = [eval_episode_seed(s, step) for s in run_seeds]
        returns = greedy_episodes(env_id, latents, arns, eval_seeds, device, observation)
        for n, ret in enumerate(returns):
            curves[n].append((step, float(ret)))
        for n, sink in streamed.items():
            sink.write(step, {"eval/return": float(returns[n])})

    for cb in callbacks:
        cb.on_phase_start("remap", config.steps)
    env = make_vector_env(env_id, runs, observation)
    # gymnasium types VectorEnv.reset's seed as one int; its vector envs take one per copy
    obs, _ = env.reset(seed=run_seeds)  # type: ignore[arg-type]
    evaluate(0)
    try:
        for step in range(1, config.steps + 1):
            s = as_states(obs)
            explore, random_action = _explore(rngs, config.epsilon, info.n_actions)
            # pi's greedy z to act with, and G's deltas for every z to label the transition
            logits, predicted = latents(s.view(n_models, repeats, obs_dim))
            with torch.no_grad():
                z = logits.argmax(dim=-1).view(runs, 1)
                greedy = arns.greedy_actions(s[:, None], z).view(runs).cpu().numpy()
            actions = np.where(explore, random_action, greedy)
            next_obs, rewards, terminated, truncated, env_out = env.step(actions)
            done = terminated | truncated
            reached = next_obs.copy()  # s' of this transition: the final observation where reset
            for n in np.flatnonzero(done).tolist():
                reached[n] = env_out["final_obs"][n]
            s_next = as_states(reached).view(n_models, repeats, obs_dim)
            z_star = latents.label(s.view(n_models, repeats, obs_dim), s_next, predicted).view(runs)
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
                    sink.write(step, window_point(window_z[n], losses, step, config.steps))
                window_z[:] = 0
                window_loss.clear()
            if step % config.eval_every == 0:
                evaluate(step)
                if config.protocol == "original":  # as remap_actions: restart after evaluating
                    restarts = [restart_seed(s, step) for s in run_seeds]
                    obs, _ = env.reset(seed=restarts)  # type: ignore[arg-type]  # (as above)
                    episode_return[:] = 0.0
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
    observation: ObservationMap | None = None,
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
            env_id, LatentStack([models[m] for m in group], device), stack, episode_seeds, device,
            observation,
        )  # fmt: skip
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

"""Training the S seeds of one group at once: an ensemble of stacked ``LatentModel``s.

At the paper's batch of 32 a training step is mostly fixed per-call overhead (op dispatch,
autograd bookkeeping, the optimizer), not arithmetic. ``LatentEnsemble`` stacks the parameters
of S models (``ilpo.networks.stacked``: every weight as (S, in, out), every bias as
(S, 1, out)) and evaluates all of them with ``LatentModel``'s own forward pass, one
``torch.baddbmm`` per layer, so S seeds share that overhead (``torch.func.vmap`` was measured
at ~1.1x, this ~2.5x at S = 12).

The seeds stay independent, as if each were trained alone by ``ilpo.training.single``:
- member i starts bit-identical to the model ``run_pipeline`` builds with seed i;
- member i draws the same batches (its own ``torch.Generator``, its own permutation per epoch);
- the loss is the sum over seeds of each seed's batch mean, so each seed's gradient is its own;
- one fused Adam over the stacked tensors keeps per-element (so per-seed) moments;
- each member has its own metrics window, sink stream, collapse detector and callback; a
  callback that stops returns False for its member only (its weights are kept as they were).

Tensors live on the ensemble's device ("cpu" or "cuda") and in its dtype (float32 unless
converted, e.g. ``.double()`` for exact comparisons); ``member(i)`` is a CPU copy. In float32
on the CPU a training step (forward, the losses of Eqs. 5, 6, 9, 10 and their gradients) runs
in ``ilpo.native``'s compiled loop seed by seed, where it compiled and knows the architecture
(``compiled_step``); torch's batched products and autograd otherwise compute the same function.
"""

from __future__ import annotations

import copy
import logging
from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from ilpo import native
from ilpo.config import CollapseConfig, LatentConfig, PretrainConfig
from ilpo.data.datasets import Transitions
from ilpo.diagnostics.collapse import (
    CollapseDetector,
    latent_histograms,
    policy_entropies,
    usage_entropies,
)
from ilpo.diagnostics.probe import ActionProbe, probe_due
from ilpo.diagnostics.signals import LatentWindow
from ilpo.losses import (
    LatentLossTerms,
    combine_latent_terms,
    guidance_weight,
    latent_loss_terms,
    pretrain_loss,
)
from ilpo.networks.stacked import StackedWeights, member_state, stack_parameters
from ilpo.networks.vector import NGF, LatentModel, seeded_latent_model
from ilpo.training.adam import Adam
from ilpo.training.callbacks import Callback, stop_message
from ilpo.training.memory import retain_freed_memory
from ilpo.training.single import (
    MetricWindow,
    as_tensors,
    report_collapse_event,
    steps_per_epoch,
    window_signals,
)
from ilpo.training.sinks import MetricsSink

log = logging.getLogger(__name__)


def resolve_device(device: str | torch.device) -> torch.device:
    """``cpu`` or an available ``cuda`` device; a clear error for anything else."""
    dev = torch.device(device)
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise ValueError(f"device {str(device)!r}: CUDA is not available in this torch build")
    if dev.type not in ("cpu", "cuda"):
        raise ValueError(f"device {str(device)!r}: use 'cpu' or 'cuda'")
    return dev


def _key(name: str) -> str:
    return name.replace(".", "__")  # ParameterDict keys cannot hold dots


class LatentEnsemble(nn.Module):
    """S ``LatentModel``s of one architecture with stacked parameters, evaluated together.

    The parameters are ``ilpo.networks.stacked``'s layout (a weight as (S, in, out), a bias as
    (S, 1, out)) and the forward pass is ``LatentModel``'s own on them (``StackedWeights``:
    one ``baddbmm`` per layer), with autograd's backward. Where ``ilpo.native`` knows the
    architecture (``knows_latent_model``: the paper's) and the tensors are float32 on the CPU,
    its compiled loop computes the same function.
    """

    def __init__(self, models: Sequence[LatentModel]) -> None:
        super().__init__()
        if not models:
            raise ValueError("an ensemble needs at least one model")
        if any(type(m) is not LatentModel for m in models):
            # the stacked pass is LatentModel's own: a subclass's overrides would be ignored
            raise TypeError("an ensemble stacks plain LatentModels (vector encoder) only")
        first = models[0]
        self.obs_dim, self.n_latents = first.obs_dim, first.n_latents
        with torch.random.fork_rng(devices=[]):  # a copy for its structure; it moves no RNG
            template = copy.deepcopy(first).requires_grad_(False)
        self._template = [template]  # in a list: not a submodule (its weights are not ours)
        self.names = [name for name, _ in first.named_parameters()]
        stacked = stack_parameters(models)
        self.params = nn.ParameterDict({_key(k): nn.Parameter(v) for k, v in stacked.items()})
        self.native = native.knows_latent_model(first)
        """Whether ``ilpo.native``'s loops implement this architecture."""
        self.size = len(models)
        self.stopped: list[str | None] = [None] * self.size
        """Why each member stopped early (its callback returned False), or None."""
        self._frozen: dict[int, dict[str, torch.Tensor]] = {}

    @classmethod
    def from_seeds(
        cls,
        seeds: Sequence[int],
        obs_dim: int,
        n_latents: int,
        *,
        width: int = NGF,
        encoder_layers: int = 1,
        generator_layers: int = 1,
        device: str | torch.device = "cpu",
    ) -> LatentEnsemble:
        """Member i is initialised exactly as the single run with ``seeds[i]`` is."""
        shape = {"encoder_layers": encoder_layers, "generator_layers": generator_layers}
        models = [seeded_latent_model(s, obs_dim, n_latents, width, **shape) for s in seeds]
        return cls(models).to(resolve_device(device))

    @property
    def template(self) -> LatentModel:
        """A model of the members' architecture (for its structure; its weights are unused)."""
        return self._template[0]

    def _stacked(self) -> dict[str, torch.Tensor]:
        return {name: self.params[_key(name)] for name in self.names}

    def _weights(self) -> StackedWeights:
        return StackedWeights(self._stacked())

    def encode(self, states: torch.Tensor) -> torch.Tensor:
        """(S, B, *obs) states -> (S, B, 256) state codes."""
        return self.template.encode(states.flatten(2), self._weights())

    def policy_logits(self, code: torch.Tensor) -> torch.Tensor:
        return self.template.policy_logits(code, self._weights())

    def predict_deltas(self, code: torch.Tensor) -> torch.Tensor:
        """G(s, z) for every seed, state and z: (S, B, 256) -> (S, B, |Z|, obs_dim)."""
        return self.template.predict_deltas(code, self._weights())

    def forward(self, states: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(S, B, obs) -> (policy logits (S, B, |Z|), predicted deltas (S, B, |Z|, obs)).

        Without gradients, in ``ilpo.native``'s compiled loop where it takes the pass.
        """
        params = list(self._stacked().values())
        if not torch.is_grad_enabled() and self.native and native.takes(states, *params):
            return native.latent_forward(params, states.flatten(2))
        code = self.encode(states)
        return self.policy_logits(code), self.predict_deltas(code)

    def compiled_step(
        self,
        states: torch.Tensor,
        deltas: torch.Tensor,
        labels: torch.Tensor | None,
        coefficients: tuple[float, float, float],
    ) -> native.LatentStep | None:
        """``ilpo.native.latent_step`` (forward, objective, backward, seed by seed in the
        cache) with the gradients written into each parameter's ``.grad``; None where the
        compiled loop does not take the pass (the caller goes through autograd)."""
        params = list(self._stacked().values())
        if not self.native or not native.takes(states, deltas, *params):
            return None
        for p in params:
            if p.grad is None:
                p.grad = torch.empty_like(p)  # written in full every step, never zeroed
        grads = [p.grad for p in params if p.grad is not None]
        return native.latent_step(params, grads, states.flatten(2), deltas, labels, coefficients)

    def _member_state(self, i: int) -> dict[str, torch.Tensor]:
        if i in self._frozen:
            return self._frozen[i]
        return member_state(self._stacked(), i, self.template)

    def member(self, i: int) -> LatentModel:
        """Member i as a plain ``LatentModel`` on the CPU (same state-dict keys and layout).

        A member that stopped early is returned as it was at the step it stopped.
        """
        if not 0 <= i < self.size:
            raise IndexError(f"member {i} of an ensemble of {self.size}")
        model = copy.deepcopy(self.template).cpu().to(self.dtype).requires_grad_(True)
        model.load_state_dict(self._member_state(i))
        return model

    def stop_member(self, i: int, reason: str) -> None:
        """Keeps member i's current weights; the loops no longer report or call back for it."""
        self._frozen[i] = self._member_state(i)
        self.stopped[i] = reason

    @property
    def device(self) -> torch.device:
        return next(iter(self.params.values())).device

    @property
    def dtype(self) -> torch.dtype:
        return next(iter(self.params.values())).dtype

    @property
    def active(self) -> list[int]:
        """Members still training (their callbacks never asked to stop)."""
        return [i for i in range(self.size) if self.stopped[i] is None]


@dataclass
class PhaseOutcome:
    """One member's end of a training phase."""

    last: dict[str, float]
    """The last metrics window written (what the single-run loop returns)."""
    detector: CollapseDetector | None = None
    """The latent phase's collapse detector (None for pre-training)."""
    stopped: str | None = None
    """Why the member stopped (in this phase or before), or None."""


def _stacked_data(
    data: Transitions | Sequence[Transitions], ensemble: LatentEnsemble
) -> tuple[torch.Tensor, torch.Tensor]:
    """(states (S, N, obs), deltas (S, N, D)): one dataset shared by all, or one per member."""
    size, device = ensemble.size, ensemble.device
    if isinstance(data, Transitions):
        states, deltas = (t.to(device) for t in as_tensors(data, ensemble.dtype))
        return states.expand(size, *states.shape), deltas.expand(size, *deltas.shape)
    if len(data) != size or len({len(d) for d in data}) != 1:
        raise ValueError(f"need {size} datasets of one length, got {[len(d) for d in data]}")
    pairs = [as_tensors(d, ensemble.dtype) for d in data]
    states = torch.stack([states for states, _ in pairs]).to(device)
    return states, torch.stack([deltas for _, deltas in pairs]).to(device)


def _stacked_labels(
    labels: np.ndarray | Sequence[np.ndarray], size: int, n: int, device: torch.device
) -> torch.Tensor:
    """Cluster labels z^1 as (S, N) int64: one labelling shared by all, or one per member."""
    z1 = torch.as_tensor(np.asarray(labels), dtype=torch.int64, device=device)
    z1 = z1.expand(size, n) if z1.dim() == 1 else z1
    if z1.shape != (size, n):
        raise ValueError(f"labels of shape {tuple(z1.shape)}, expected ({n},) or ({size}, {n})")
    return z1


def _member_batches(
    generators: list[torch.Generator], n: int, batch_size: int, device: torch.device
) -> Iterator[torch.Tensor]:
    """One epoch of (S, B) indices: row i is exactly the single run's batch of seed i."""
    perms = torch.stack([torch.randperm(n, generator=g) for g in generators]).to(device)
    yield from perms.split(batch_size, dim=1)


def _check(ensemble: LatentEnsemble, *sequences: Sequence[object]) -> None:
    for seq in sequences:
        if len(seq) != ensemble.size:
            raise ValueError(f"expected one entry per member ({ensemble.size}), got {len(seq)}")


def _adam(ensemble: LatentEnsemble, lr: float, beta1: float) -> Adam:
    # One fused Adam over the stacked tensors: its moments are per element, so per seed.
    return Adam(ensemble.parameters(), lr=lr, betas=(beta1, 0.999), fused=True)


def _not_run(ensemble: LatentEnsemble) -> list[PhaseOutcome]:
    return [PhaseOutcome({}, stopped=reason) for reason in ensemble.stopped]


def _pretrain_objective(
    ensemble: LatentEnsemble, s: torch.Tensor, delta: torch.Tensor, labels: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Eq. 9 per seed (the (S,) dynamics and policy terms) and the batch's policy logits; the
    gradient of the seeds' summed loss is in each parameter's ``.grad``."""
    step = ensemble.compiled_step(s, delta, labels, (0.0, 0.0, 1.0))
    if step is not None:
        return step.losses[:, 2], step.losses[:, 3], step.logits
    logits, predictions = ensemble(s)
    # the label picks the mode of G to train and is pi's target
    loss_dyn, loss_pol = pretrain_loss(delta, predictions, labels, logits.softmax(dim=-1))
    ensemble.zero_grad(set_to_none=True)
    (loss_dyn + loss_pol).sum().backward()  # a sum of per-seed losses: each seed's own gradient
    return loss_dyn.detach(), loss_pol.detach(), logits.detach()


def _latent_objective(
    ensemble: LatentEnsemble,
    s: torch.Tensor,
    delta: torch.Tensor,
    guidance: tuple[torch.Tensor, float] | None,
) -> tuple[LatentLossTerms, torch.Tensor, torch.Tensor]:
    """Eqs. 5 + 6 (+ Eq. 10's weighted Eq. 9 when guided) per seed, the batch's policy probs
    and predictions; the gradient of the seeds' summed loss is in each parameter's ``.grad``."""
    labels, weight = (None, 0.0) if guidance is None else guidance
    step = ensemble.compiled_step(s, delta, labels, (1.0, 1.0, weight))
    if step is not None:
        l_min, l_exp, dyn, pol = step.losses.t()
        pretrain = None if guidance is None else (dyn, pol)
        terms = combine_latent_terms(l_min, l_exp, step.winners, pretrain, weight)
        return terms, step.probs, step.predictions
    logits, predictions = ensemble(s)
    terms = latent_loss_terms(delta, logits, predictions, guidance)
    ensemble.zero_grad(set_to_none=True)
    terms.total.sum().backward()  # a sum of per-seed losses: each seed's own gradient
    return terms, logits.detach().softmax(dim=-1), predictions.detach()


def pretrain_ensemble(
    ensemble: LatentEnsemble,
    data: Transitions | Sequence[Transitions],
    labels: np.ndarray | Sequence[np.ndarray],
    config: PretrainConfig,
    *,
    seeds: Sequence[int],
    sinks: Sequence[MetricsSink],
    callbacks: Sequence[Callback],
    log_every: int,
) -> list[PhaseOutcome]:
    """``ilpo.training.single.pretrain`` (Eq. 9) for every member at once; one outcome per
    member."""
    _check(ensemble, seeds, sinks, callbacks)
    retain_freed_memory()  # the stacked tensors would page-fault in again every step
    device, size = ensemble.device, ensemble.size
    states, deltas = _stacked_data(data, ensemble)
    n, per_epoch = states.shape[1], steps_per_epoch(states.shape[1], config.batch_size)
    z1 = _stacked_labels(labels, size, n, device)
    rows = torch.arange(size, device=device)[:, None]
    total = config.epochs * per_epoch
    optimizer = _adam(ensemble, config.lr, config.beta1)
    generators = [torch.Generator().manual_seed(seed) for seed in seeds]
    windows = [MetricWindow(ensemble.n_latents) for _ in seeds]
    usage_sum = torch.zeros(size, ensemble.n_latents, dtype=torch.int64, device=device)
    outcomes = _not_run(ensemble)
    for i in ensemble.active:
        callbacks[i].on_phase_start("pretrain", total)
    ensemble.train()
    step = 0
    for epoch in range(config.epochs):
        if not ensemble.active:
            break
        for idx in _member_batches(generators, n, config.batch_size, device):
            s, delta, labels_b = states[rows, idx], deltas[rows, idx], z1[rows, idx]
            # Eq. 9 per seed, (S,), each seed's gradient in .grad
            loss_dyn, loss_pol, logits = _pretrain_objective(ensemble, s, delta, labels_b)
            loss = loss_dyn + loss_pol
            optimizer.step()

            step += 1
            choices = logits.argmax(dim=-1)
            hist = latent_histograms(choices, ensemble.n_latents)  # (S, |Z|)
            accuracy = (choices == labels_b).float().mean(dim=-1)
            unique = (hist > 0).sum(dim=-1).float()
            columns = [loss_dyn, loss_pol, loss, accuracy, unique]
            per_seed = torch.stack([c.detach().double() for c in columns])
            usage_sum += hist  # the windows' counts, summed for all members at once
            flush = step % log_every == 0 or step == total
            for i, (dyn, pol, tot, acc, uniq) in enumerate(per_seed.t().tolist()):
                if ensemble.stopped[i] is not None:
                    continue
                windows[i].add(
                    {
                        "loss_dynamics": dyn,
                        "loss_policy": pol,
                        "loss_total": tot,
                        "label_accuracy": acc,
                        "unique_latents": uniq,
                    }
                )
                if flush:
                    windows[i].add_counts(usage=usage_sum[i])
                    last = windows[i].flush("pretrain")
                    last.update({"pretrain/epoch": float(epoch), "pretrain/progress": step / total})
                    sinks[i].write(step, last)
                    outcomes[i].last = last
                if callbacks[i].on_step("pretrain", step, total) is False:
                    ensemble.stop_member(i, stop_message("pretrain", step))
                    outcomes[i].stopped = ensemble.stopped[i]
            if flush:
                usage_sum.zero_()
            if not ensemble.active:
                break
    for i in ensemble.active:
        callbacks[i].on_phase_end("pretrain")
    return outcomes


def learn_latent_policy_ensemble(
    ensemble: LatentEnsemble,
    data: Transitions | Sequence[Transitions],
    config: LatentConfig,
    collapse: CollapseConfig,
    *,
    seeds: Sequence[int],
    sinks: Sequence[MetricsSink],
    callbacks: Sequence[Callback],
    log_every: int,
    guidance_labels: np.ndarray | Sequence[np.ndarray] | None = None,
    probe: ActionProbe | None = None,
) -> list[PhaseOutcome]:
    """``ilpo.training.single.learn_latent_policy`` (Eqs. 5, 6; guided: Eq. 10) for every member at
    once.

    Each member's outcome has its last metrics window and its collapse detector; the window
    signals (and the diagnostics-only ``probe``) are computed for all members at once.
    """
    _check(ensemble, seeds, sinks, callbacks)
    retain_freed_memory()  # the stacked tensors would page-fault in again every step
    device, size = ensemble.device, ensemble.size
    states, deltas = _stacked_data(data, ensemble)
    n, per_epoch = states.shape[1], steps_per_epoch(states.shape[1], config.batch_size)
    z1 = None if guidance_labels is None else _stacked_labels(guidance_labels, size, n, device)
    rows = torch.arange(size, device=device)[:, None]
    total = config.epochs * per_epoch
    optimizer = _adam(ensemble, config.lr, config.beta1)
    generators = [torch.Generator().manual_seed(seed) for seed in seeds]
    windows = [MetricWindow(ensemble.n_latents) for _ in seeds]
    usage_sum = torch.zeros(size, ensemble.n_latents, dtype=torch.int64, device=device)
    wins_sum = torch.zeros_like(usage_sum)
    signals = LatentWindow(ensemble.n_latents, collapse.dead_after, (size,), device)
    outcomes = _not_run(ensemble)
    for i in ensemble.active:
        outcomes[i].detector = CollapseDetector.from_config(collapse, ensemble.n_latents)
        callbacks[i].on_phase_start("latent", total)
    ensemble.train()
    step = 0
    for epoch in range(config.epochs):
        if not ensemble.active:
            break
        weight = guidance_weight(epoch, config.epochs)  # Eq. 10: 1 - e/N
        for idx in _member_batches(generators, n, config.batch_size, device):
            s, delta = states[rows, idx], deltas[rows, idx]
            guidance = None if z1 is None else (z1[rows, idx], weight)
            # Eqs. 5 + 6 (+ Eq. 10's weighted Eq. 9 when guided), per seed: (S,) losses, each
            # seed's gradient in .grad
            terms, probs, predictions = _latent_objective(ensemble, s, delta, guidance)
            optimizer.step()

            step += 1
            choices = probs.argmax(dim=-1)
            usage = latent_histograms(choices, ensemble.n_latents)  # (S, |Z|)
            min_wins = latent_histograms(terms.winners, ensemble.n_latents)
            mean_entropy = policy_entropies(probs)  # (S,)
            signals.add(step, probs, choices, terms.winners, usage, mean_entropy)
            # One (k, S) float64 tensor and one .tolist(): float32 values are exact in it.
            losses = [terms.loss_min, terms.loss_exp, terms.total]
            if terms.loss_pretrain is not None:
                losses.append(terms.loss_pretrain)
            unique = (usage > 0).sum(dim=-1)
            columns = [*losses, unique, usage_entropies(usage), mean_entropy]
            per_seed = torch.stack([c.detach().double() for c in columns])
            usage_sum += usage  # the windows' counts, summed for all members at once
            wins_sum += min_wins
            flush = step % log_every == 0 or step == total
            member_signals: list[dict[str, float]] = []
            if flush:  # the window signals of all members at once, one .tolist()
                window = signals.flush(step, predictions, delta)
                names = list(window)
                table = torch.stack([window[k] for k in names]).t().tolist()
                greedy = None
                if probe is not None and probe_due(step, total, collapse.probe_every, log_every):
                    greedy = probe.greedy_latents(ensemble)
                for i, row in enumerate(table):
                    scores = None if probe is None or greedy is None else probe.scores(greedy[i])
                    member_signals.append(
                        window_signals(dict(zip(names, row, strict=True)), scores)
                    )
            for i, values in enumerate(per_seed.t().tolist()):
                if ensemble.stopped[i] is not None:
                    continue
                detector = outcomes[i].detector
                assert detector is not None
                scalars = _latent_scalars(values, terms.guidance_weight)
                event = detector.update(step, int(scalars["unique_latents"]))
                who = f"seed {seeds[i]}: "
                stop = report_collapse_event(
                    event, detector, collapse, callbacks[i], step, epoch, who
                )
                windows[i].add(scalars)
                if flush:
                    event = detector.observe(step, member_signals[i])
                    stop = stop or report_collapse_event(
                        event, detector, collapse, callbacks[i], step, epoch, who
                    )
                    windows[i].add_counts(usage=usage_sum[i], min_wins=wins_sum[i])
                    last = windows[i].flush("latent")
                    last.update({f"latent/{k}": v for k, v in member_signals[i].items()})
                    last.update(
                        {
                            "latent/epoch": float(epoch),
                            "latent/progress": step / total,
                            "latent/collapsed": float(detector.collapsed_now),
                            "latent/alarm": float(detector.alarm),
                        }
                    )
                    sinks[i].write(step, last)
                    outcomes[i].last = last
                if stop is not None:
                    ensemble.stop_member(i, stop)
                    outcomes[i].stopped = stop
                elif callbacks[i].on_step("latent", step, total) is False:
                    ensemble.stop_member(i, stop_message("latent", step))
                    outcomes[i].stopped = ensemble.stopped[i]
            if flush:
                usage_sum.zero_()
                wins_sum.zero_()
            if not ensemble.active:
                break
    for i in ensemble.active:
        callbacks[i].on_phase_end("latent")
    return outcomes


def _latent_scalars(values: list[float], weight: float | None) -> dict[str, float]:
    """One seed's step values, named and ordered as ``learn_latent_policy`` reports them."""
    scalars = {"loss_min": values[0], "loss_exp": values[1], "loss_total": values[2]}
    rest = values[3:]
    if weight is not None:
        scalars.update(loss_pretrain=rest[0], guidance_weight=weight)
        rest = rest[1:]
    unique, usage, policy = rest
    scalars.update(unique_latents=unique, usage_entropy=usage, policy_entropy=policy)
    return scalars

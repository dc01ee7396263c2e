"""Adam without ``torch.optim``: the same update, bit for bit, for a run's few optimizers.

Building any ``torch.optim`` optimizer imports ``torch._dynamo`` (its ``add_param_group`` and
``step`` are wrapped to keep the compiler out): about 2 s of CPU, more than ``import torch``
itself, paid by every training process before its first step, while nothing here compiles.
``Adam`` keeps torch's state and arithmetic for the two forms the runs use (no weight decay,
no AMSGrad, not maximising):

- ``fused=True``: ``torch.optim.Adam(fused=True)``'s one kernel over all tensors
  (``torch._fused_adam_``, float32 step counters on the parameters' device);
- ``fused=False``: the single-tensor loop ``torch.optim.Adam`` takes on the CPU by default.

``tests/test_adam.py`` checks both against ``torch.optim.Adam`` with ``torch.equal``.
"""

from __future__ import annotations

from collections.abc import Iterable

import torch


class Adam:
    """``torch.optim.Adam(params, lr, betas, eps, fused=...)``'s ``step`` and ``zero_grad``."""

    def __init__(
        self,
        params: Iterable[torch.Tensor],
        lr: float = 1e-3,
        betas: tuple[float, float] = (0.9, 0.999),
        eps: float = 1e-8,
        fused: bool = False,
    ) -> None:
        self.params = list(params)
        if not self.params:
            raise ValueError("Adam got an empty parameter list")
        self.lr, self.beta1, self.beta2, self.eps = float(lr), betas[0], betas[1], eps
        self.fused = fused
        # per parameter, created at its first gradient (as torch does): step, m, v
        self._state: dict[int, tuple[torch.Tensor, torch.Tensor, torch.Tensor]] = {}

    def zero_grad(self, set_to_none: bool = True) -> None:
        for p in self.params:
            if set_to_none:
                p.grad = None
            elif p.grad is not None:
                p.grad.detach_().zero_()

    def _state_of(self, i: int, p: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        if i not in self._state:
            step = (
                torch.zeros((), dtype=torch.float32, device=p.device)
                if self.fused
                else torch.tensor(0.0, dtype=_scalar_dtype(), device="cpu")
            )
            m = torch.zeros_like(p, memory_format=torch.preserve_format)
            v = torch.zeros_like(p, memory_format=torch.preserve_format)
            self._state[i] = (step, m, v)
        return self._state[i]

    @torch.no_grad()
    def step(self) -> None:
        live = [(i, p, p.grad) for i, p in enumerate(self.params) if p.grad is not None]
        if not live:
            return
        if any(grad.is_sparse for _, _, grad in live):
            raise RuntimeError("Adam does not support sparse gradients")
        states = [self._state_of(i, p) for i, p, _ in live]
        params, grads = [p for _, p, _ in live], [grad for _, _, grad in live]
        if self.fused:
            self._fused(params, grads, states)
        else:
            self._single(params, grads, states)

    def _fused(
        self,
        params: list[torch.Tensor],
        grads: list[torch.Tensor],
        states: list[tuple[torch.Tensor, torch.Tensor, torch.Tensor]],
    ) -> None:
        # one call per (device, dtype), in first-seen order, as torch groups them
        groups: dict[tuple[torch.device, torch.dtype], list[int]] = {}
        for k, p in enumerate(params):
            groups.setdefault((p.device, p.dtype), []).append(k)
        for ks in groups.values():
            steps = [states[k][0] for k in ks]
            torch._foreach_add_(steps, 1)
            torch._fused_adam_(
                [params[k] for k in ks],
                [grads[k] for k in ks],
                [states[k][1] for k in ks],
                [states[k][2] for k in ks],
                [],
                steps,
                amsgrad=False,
                lr=self.lr,
                beta1=self.beta1,
                beta2=self.beta2,
                weight_decay=0.0,
                eps=self.eps,
                maximize=False,
                grad_scale=None,
                found_inf=None,
            )

    def _single(
        self,
        params: list[torch.Tensor],
        grads: list[torch.Tensor],
        states: list[tuple[torch.Tensor, torch.Tensor, torch.Tensor]],
    ) -> None:
        beta1, beta2 = self.beta1, self.beta2
        for p, grad, (step_t, m, v) in zip(params, grads, states, strict=True):
            step_t += 1
            m.lerp_(grad, 1 - beta1)
            v.mul_(beta2).addcmul_(grad, grad, value=1 - beta2)
            step = step_t.item()
            bias_correction1 = 1 - beta1**step
            bias_correction2 = 1 - beta2**step
            step_size = self.lr / bias_correction1
            denom = (v.sqrt() / bias_correction2**0.5).add_(self.eps)
            p.addcdiv_(m, denom, value=-step_size)


def _scalar_dtype() -> torch.dtype:
    return torch.float64 if torch.get_default_dtype() == torch.float64 else torch.float32

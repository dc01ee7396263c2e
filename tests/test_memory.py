"""Freed memory stays in the process: a batched training step does not page-fault anew."""

from __future__ import annotations

import platform
import resource

import pytest
import torch

from ilpo.losses import latent_loss_terms
from ilpo.training.ensemble import LatentEnsemble, _adam
from ilpo.training.memory import retain_freed_memory


@pytest.mark.skipif(platform.libc_ver()[0] != "glibc", reason="glibc's malloc only")
def test_ensemble_steps_reuse_freed_memory_without_page_faults() -> None:
    assert retain_freed_memory()
    torch.manual_seed(0)
    ensemble = LatentEnsemble.from_seeds(list(range(12)), 2, 3)
    optimizer = _adam(ensemble, 2e-4, 0.5)
    states, deltas = torch.randn(12, 32, 2), torch.randn(12, 32, 2)

    def step() -> None:
        logits, predictions = ensemble(states)
        optimizer.zero_grad(set_to_none=True)
        latent_loss_terms(deltas, logits, predictions).total.sum().backward()
        optimizer.step()

    for _ in range(10):  # the heap grows to the step's peak once
        step()
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    for _ in range(10):
        step()
    faults = resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before
    # glibc's default (mmap for large blocks, heap trimming) faults ~1,500 pages per step here,
    # 15,000 in 10 steps; what is left is the interpreter's own small allocations
    assert faults < 1_500, f"{faults} page faults in 10 steps"

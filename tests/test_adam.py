"""ilpo.training.adam.Adam is torch.optim.Adam, bit for bit, without importing torch._dynamo."""

from __future__ import annotations

import subprocess
import sys

import pytest
import torch

from ilpo.training.adam import Adam


def _problem(seed: int) -> tuple[torch.nn.Module, torch.nn.Module]:
    torch.manual_seed(seed)
    net = torch.nn.Sequential(torch.nn.Linear(5, 7), torch.nn.LeakyReLU(0.2), torch.nn.Linear(7, 3))
    twin = torch.nn.Sequential(
        torch.nn.Linear(5, 7), torch.nn.LeakyReLU(0.2), torch.nn.Linear(7, 3)
    )
    twin.load_state_dict(net.state_dict())
    return net, twin


@pytest.mark.parametrize("fused", [True, False])
@pytest.mark.parametrize("betas", [(0.9, 0.999), (0.5, 0.999)])
def test_every_step_equals_torch_optim_adam(fused: bool, betas: tuple[float, float]) -> None:
    net, twin = _problem(0)
    ours = Adam(net.parameters(), lr=2e-3, betas=betas, fused=fused)
    theirs = torch.optim.Adam(twin.parameters(), lr=2e-3, betas=betas, fused=fused)
    gen = torch.Generator().manual_seed(1)
    for step in range(40):
        x = torch.randn(16, 5, generator=gen)
        for model, opt in ((net, ours), (twin, theirs)):
            opt.zero_grad(set_to_none=True)
            out = model(x)
            # every 5th step the last layer gets no gradient: its state must wait, as torch's
            loss = out[:, 0].pow(2).mean() if step % 5 == 4 else out.pow(2).mean()
            if step % 5 == 4:
                model[2].weight.grad = model[2].bias.grad = None
                loss = model[0](x).pow(2).mean()
            loss.backward()
            opt.step()
        for a, b in zip(net.parameters(), twin.parameters(), strict=True):
            assert torch.equal(a, b), (step, (a - b).abs().max().item())


def test_zero_grad_keeps_or_drops_the_gradients_as_asked() -> None:
    net, _ = _problem(0)
    opt = Adam(net.parameters())
    net(torch.ones(1, 5)).sum().backward()
    opt.zero_grad(set_to_none=False)
    assert all(p.grad is not None and not p.grad.any() for p in net.parameters())
    opt.zero_grad()
    assert all(p.grad is None for p in net.parameters())


def test_a_training_step_imports_no_dynamo() -> None:
    # torch.optim's optimizers import torch._dynamo (about 2 s of CPU) when built
    code = (
        "import sys, torch\n"
        "from ilpo.training.adam import Adam\n"
        "m = torch.nn.Linear(3, 2); opt = Adam(m.parameters(), fused=True)\n"
        "m(torch.ones(4, 3)).sum().backward(); opt.step(); opt.zero_grad()\n"
        "print('torch._dynamo' in sys.modules)\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "False"

"""Action remapping labels transitions with the right latent and learns from the environment."""

from __future__ import annotations

import numpy as np
import torch

from ilpo.config import RemapConfig
from ilpo.networks.vector import LatentModel
from ilpo.remapping.single import label_latent, remap_actions
from ilpo.testing import FixedDynamicsModel
from ilpo.training.callbacks import Callback
from ilpo.training.sinks import MemorySink


def test_z_star_is_the_latent_whose_prediction_explains_the_transition() -> None:
    # Given G predicting +x for z=0, -x for z=1 and +y for z=2
    model = FixedDynamicsModel(np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0]]))
    s = torch.tensor([0.5, 0.5])
    # When transitions are labelled, then z* is the closest predicted next state
    assert label_latent(model, s, s + torch.tensor([0.9, 0.1])) == 0
    assert label_latent(model, s, s + torch.tensor([-1.2, 0.2])) == 1
    assert label_latent(model, s, s + torch.tensor([0.1, 0.8])) == 2


def test_remapping_runs_its_budget_and_evaluates_on_schedule() -> None:
    torch.manual_seed(0)
    model = LatentModel(4, 2)
    sink = MemorySink()
    config = RemapConfig(steps=100, eval_every=25, batch_size=8)
    result = remap_actions(
        model, "CartPole-v1", config, seed=0, sink=sink, callback=Callback(), log_every=10
    )
    assert [s for s, _ in result.return_curve] == [0, 25, 50, 75, 100]
    assert sum(result.zstar_counts) == 100
    assert [s for s, _ in sink.series("eval/return")] == [0, 25, 50, 75, 100]
    assert sink.series("remap/loss")  # ARN trained once 8 samples existed
    # the latent model stays frozen during remapping
    assert all(not p.requires_grad for p in model.parameters())


class CartPoleOracle(LatentModel):
    """A latent model that knows CartPole: G(s, z) is the true next-state delta of action
    1 - z (the environment's own step from s), so z* labels every transition with its true
    action, swapped; pi(z|s) picks the latent of a PD controller's action (500 on CartPole)."""

    def __init__(self) -> None:
        super().__init__(4, 2)
        import gymnasium as gym

        self.sim = gym.make("CartPole-v1").unwrapped
        self.sim.reset(seed=0)

    def encode(self, states: torch.Tensor) -> torch.Tensor:
        return states.flatten(1)

    def policy_logits(self, code: torch.Tensor) -> torch.Tensor:
        push_right = 0.1 * code[:, 0] + 0.5 * code[:, 1] + 5 * code[:, 2] + code[:, 3]
        return torch.stack([push_right, -push_right], dim=1)  # latent 0 is action 1

    def predict_deltas(self, code: torch.Tensor) -> torch.Tensor:
        out = torch.zeros(code.shape[0], 2, 4)
        for i, s in enumerate(code.double().numpy()):
            for z in (0, 1):
                self.sim.state = s.copy()
                s_next = self.sim.step(1 - z)[0]
                out[i, z] = torch.as_tensor(s_next - s, dtype=torch.float32)
        return out


def test_remapping_the_true_labels_imitates_the_latent_policy() -> None:
    """With z* the true (swapped) action of every transition, the ARN learns a = 1 - z and the
    greedy agent plays the latent policy's controller: ~500 per episode, where an agent acting
    at random gets 22 on average and less than 90 in 2,000 episodes."""
    from ilpo.remapping.evaluate import LatentAgent
    from ilpo.remapping.single import final_evaluation

    torch.manual_seed(0)
    model = CartPoleOracle()
    s = torch.tensor([0.01, -0.02, 0.03, 0.04])
    assert label_latent(model, s, s + model.predict_deltas(s[None])[0, 0]) == 0
    config = RemapConfig(steps=120, eval_every=60, batch_size=8)
    result = remap_actions(
        model, "CartPole-v1", config, seed=0, sink=MemorySink(), callback=Callback(), log_every=60
    )
    # the transitions' labels: both actions were taken, each labelled by its own latent
    assert min(result.zstar_counts) > 10
    states = torch.randn(256, 4) * 0.05
    latents = torch.randint(0, 2, (256,))
    assert torch.equal(result.arn(states, latents).argmax(dim=1), 1 - latents)
    returns = final_evaluation(model, result.arn, "CartPole-v1", 2, seed=0, callback=Callback())
    assert min(returns) >= 400, returns
    assert result.return_curve[-1][1] >= 400, result.return_curve
    agent = LatentAgent(model, result.arn)
    assert (
        agent(np.array([0.0, 0.0, 0.05, 0.0], dtype=np.float32)) == 1
    )  # leaning right: push right

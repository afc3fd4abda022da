"""GAE and the PPO loss pieces on tiny tensors, against hand-computed values."""

from __future__ import annotations

import math

import pytest
import torch

from mvp.rl.gae import compute_gae
from mvp.rl.networks import SELU, ActorCritic, RunningNorm, StateInput, mlp
from mvp.rl.ppo import PPO, PPOConfig, cosine_lr, policy_loss, value_loss
from mvp.rl.storage import RolloutStorage
from mvp.runs import NonFiniteLossError


def test_gae_hand_computed() -> None:
    # One env, 3 steps: step 0 normal, step 1 truncated (bootstrap from the final obs), step 2
    # terminated (cut). gamma = 0.5, lambda = 0.5.
    rewards = torch.tensor([[1.0], [2.0], [3.0]])
    values = torch.tensor([[0.5], [1.0], [2.0]])
    terminated = torch.tensor([[False], [False], [True]])
    truncated = torch.tensor([[False], [True], [False]])
    final_values = torch.tensor([[0.0], [4.0], [0.0]])
    last_values = torch.tensor([10.0])
    adv, ret = compute_gae(
        rewards, values, terminated, truncated, final_values, last_values, gamma=0.5, gae_lambda=0.5
    )
    d2 = 3.0 + 0.0 - 2.0  # terminated: no bootstrap
    a2 = d2
    d1 = 2.0 + 0.5 * 4.0 - 1.0  # truncated: bootstrap from V(final obs), not V(s_2)
    a1 = d1  # done at step 1 cuts the recursion
    d0 = 1.0 + 0.5 * 1.0 - 0.5
    a0 = d0 + 0.25 * a1
    torch.testing.assert_close(adv[:, 0], torch.tensor([a0, a1, a2]))
    torch.testing.assert_close(ret, adv + values)


def test_gae_bootstraps_last_value_when_not_done() -> None:
    adv, _ = compute_gae(
        torch.zeros(1, 2),
        torch.zeros(1, 2),
        torch.zeros(1, 2, dtype=torch.bool),
        torch.zeros(1, 2, dtype=torch.bool),
        torch.zeros(1, 2),
        torch.tensor([1.0, 2.0]),
        gamma=0.9,
        gae_lambda=0.95,
    )
    torch.testing.assert_close(adv[0], torch.tensor([0.9, 1.8]))


def test_policy_loss_clips_ratio() -> None:
    old = torch.zeros(3)
    new = torch.log(torch.tensor([1.5, 0.5, 1.05]))
    adv = torch.tensor([1.0, -1.0, 2.0])
    # ratios 1.5, 0.5, 1.05 with clip 0.1: min(r A, clip(r) A) = 1.1, -0.9... min(-0.5, -0.9) = -0.9
    expected = -torch.tensor([1.1, -0.9, 2.1]).mean()
    torch.testing.assert_close(policy_loss(new, old, adv, 0.1), expected)


def test_value_loss_plain_and_clipped() -> None:
    values, old, returns = torch.tensor([2.0]), torch.tensor([1.0]), torch.tensor([3.0])
    torch.testing.assert_close(value_loss(values, old, returns, None), torch.tensor(1.0))
    # clipped value 1.1 -> error 1.9^2 = 3.61 > 1.0: the larger one is taken
    torch.testing.assert_close(value_loss(values, old, returns, 0.1), torch.tensor(1.9**2))


def test_cosine_schedule() -> None:
    assert cosine_lr(1e-3, 0, 10) == pytest.approx(1e-3)
    assert cosine_lr(1e-3, 5, 10) == pytest.approx(5e-4)
    assert cosine_lr(1e-3, 10, 10) == pytest.approx(0.0, abs=1e-12)


def test_selu_matches_torch_values_and_gradients() -> None:
    x = (torch.randn(4000, dtype=torch.float64) * 20).requires_grad_()  # up to e^-80 and 80
    ours, theirs = SELU()(x), torch.nn.functional.selu(x)
    torch.testing.assert_close(ours, theirs)
    (g_ours,) = torch.autograd.grad(ours.sum(), x)
    (g_theirs,) = torch.autograd.grad(theirs.sum(), x)
    torch.testing.assert_close(g_ours, g_theirs)
    small = torch.randn(30, dtype=torch.float64).requires_grad_()
    assert torch.autograd.gradcheck(SELU(), (small,))
    x32 = torch.randn(2048, 64) * 5
    torch.testing.assert_close(SELU()(x32), torch.nn.functional.selu(x32), atol=1e-5, rtol=1e-5)
    with torch.no_grad():  # no slope kept without gradients; same values
        torch.testing.assert_close(SELU()(x32), torch.nn.functional.selu(x32), atol=1e-5, rtol=1e-5)


def test_actor_critic_init() -> None:
    torch.manual_seed(0)
    model = ActorCritic(StateInput(10), action_dim=4)
    torch.testing.assert_close(model.log_std.exp(), torch.ones(4))
    hidden = [m for m in model.actor if isinstance(m, torch.nn.Linear)]
    assert [h.out_features for h in hidden] == [256, 128, 64, 4]
    assert all(isinstance(m, SELU) for m in list(model.actor)[1:-1:2])
    # orthogonal with gain 0.01 on the policy head: rows have norm 0.01
    torch.testing.assert_close(
        hidden[-1].weight.norm(dim=1), torch.full((4,), 0.01), rtol=1e-4, atol=1e-6
    )
    value_head = [m for m in model.critic if isinstance(m, torch.nn.Linear)][-1]
    assert value_head.weight.norm().item() == pytest.approx(1.0, rel=1e-4)
    first = hidden[0].weight  # (256, 10): orthonormal columns scaled by sqrt(2)
    torch.testing.assert_close(first.T @ first, 2 * torch.eye(10), atol=1e-5, rtol=1e-5)
    assert model.actor is not model.critic and set(map(id, model.actor.parameters())).isdisjoint(
        map(id, model.critic.parameters())
    )


def test_evaluate_matches_act() -> None:
    torch.manual_seed(0)
    model = ActorCritic(StateInput(5), action_dim=3)
    obs = {"state": torch.randn(7, 5)}
    actions, log_probs, values = model.act(obs)
    lp, ent, v = model.evaluate(obs, actions)
    torch.testing.assert_close(lp, log_probs)
    torch.testing.assert_close(v, values)
    assert ent.shape == (7,) and math.isfinite(ent.sum().item())
    mean, _, _ = model.act(obs, deterministic=True)
    torch.testing.assert_close(mean, model.actor(obs["state"]))
    assert mlp(3, (4,), 2, 1.0)[0].out_features == 4


def test_running_norm_merges_batches_like_one_batch_and_clips() -> None:
    torch.manual_seed(0)
    norm = RunningNorm(3)
    x = torch.randn(40, 3) * torch.tensor([0.1, 2.0, 1e-3]) + torch.tensor([0.5, -1.0, 0.4])
    torch.testing.assert_close(norm(x), x.clamp(-5, 5))  # the identity before any update
    for part in (x[:7], x[7:8], x[8:]):  # unequal batches, one of a single row
        norm.update(part)
    assert norm.count.item() == 40
    torch.testing.assert_close(norm.mean, x.double().mean(0))
    torch.testing.assert_close(norm.var, x.double().var(0, unbiased=False))
    y = norm(x)
    torch.testing.assert_close(y.mean(0), torch.zeros(3), atol=1e-5, rtol=0)
    var = norm.var.float()
    expected_std = (var / (var + 1e-8)).sqrt()  # eps 1e-8 on the variance: 0.995 at std 1e-3
    torch.testing.assert_close(y.std(0, unbiased=False), expected_std, atol=1e-4, rtol=0)
    far = norm(torch.tensor([[0.5, -1.0, 0.5]]))  # 0.1 off in a feature of std 1e-3
    assert far[0, 2].item() == 5.0 and y.dtype == x.dtype
    norm.update(torch.empty(0, 3))  # an empty batch changes nothing
    assert norm.count.item() == 40


def test_state_input_normalises_only_when_asked_and_keeps_its_statistics() -> None:
    obs = {"state": torch.tensor([[1.0, 2.0], [3.0, 6.0]])}
    plain = StateInput(2)
    plain.update_normalizer(obs)  # a no-op without a normaliser
    assert torch.equal(plain(obs), obs["state"]) and not list(plain.state_dict())
    normed = StateInput(2, normalize=True)
    normed.update_normalizer(obs)
    torch.testing.assert_close(normed(obs), torch.tensor([[-1.0, -1.0], [1.0, 1.0]]))
    model = ActorCritic(StateInput(2, normalize=True), action_dim=1)
    model.load_state_dict(ActorCritic(normed, action_dim=1).state_dict())  # saved and reloaded
    torch.testing.assert_close(model.input.norm.mean, torch.tensor([2.0, 4.0], dtype=torch.float64))


def test_running_norm_denormalize_inverts_it() -> None:
    norm = RunningNorm(2, clip=math.inf)
    norm.update(torch.tensor([[0.0, 10.0], [4.0, 30.0]]))
    x = torch.tensor([[-3.0, 100.0], [2.0, 20.0]])
    torch.testing.assert_close(norm.denormalize(norm(x)), x)
    torch.testing.assert_close(norm(x), torch.tensor([[-2.5, 8.0], [0.0, 0.0]]))


def _value_rollout(model: ActorCritic, steps: int = 4, envs: int = 8) -> RolloutStorage:
    """A rollout of random states whose returns are 1000 + 100 * state[0]."""
    storage = RolloutStorage(steps, envs, {"state": (3,)}, 2, torch.device("cpu"))
    for _ in range(steps):
        obs = {"state": torch.randn(envs, 3)}
        with torch.no_grad():
            actions, log_probs, values = model.act(obs)
        zeros = torch.zeros(envs)
        storage.add(obs, actions, log_probs, values, zeros, zeros.bool(), zeros.bool(), zeros)
    storage.advantages = torch.randn(steps, envs)
    storage.returns = 1000.0 + 100.0 * storage.obs["state"][..., 0]
    return storage


def test_value_normalisation_fits_the_critic_in_standardised_units() -> None:
    torch.manual_seed(0)
    model = ActorCritic(StateInput(3), action_dim=2, normalize_value=True)
    assert model.value_norm is not None
    storage = _value_rollout(model)
    cfg = PPOConfig(epochs=1, num_minibatches=1)  # value clip on
    stats = PPO(model, cfg, total_iterations=1, learning_rate=0.0).update(storage)
    returns = storage.returns.reshape(-1).double()
    assert model.value_norm.count.item() == 32  # merged before the update
    torch.testing.assert_close(model.value_norm.mean, returns.mean().reshape(1))
    obs = {"state": storage.obs["state"].reshape(32, 3)}
    # The statistics moved from (0, 1) to (1000, 100), yet the critic's values in return units
    # are the rollout's: its output layer was rescaled with them, so the clip around the
    # rollout's values does not cut the loss (at learning rate 0, the clipped loss is the plain).
    torch.testing.assert_close(model.value(obs), storage.values.reshape(-1), rtol=1e-5, atol=1e-4)
    raw = model.critic(obs["state"]).squeeze(-1)  # the critic's own output
    values = model.value(obs)  # in return units
    std = returns.std(unbiased=False).float()
    torch.testing.assert_close(values, raw * std + returns.mean().float(), rtol=1e-5, atol=1e-3)
    torch.testing.assert_close(model.standardize_value(values), raw, rtol=1e-4, atol=1e-4)
    standardized = (storage.returns.reshape(-1) - returns.mean().float()) / std
    assert stats["value_loss"] == pytest.approx((raw - standardized).pow(2).mean().item(), rel=1e-4)
    # Saved and reloaded with the model.
    other = ActorCritic(StateInput(3), action_dim=2, normalize_value=True)
    other.load_state_dict(model.state_dict())
    torch.testing.assert_close(other.value(obs), values)
    plain = ActorCritic(StateInput(3), action_dim=2)
    assert plain.value_norm is None and "value_norm.mean" not in plain.state_dict()
    torch.testing.assert_close(plain.standardize_value(values), values)


@pytest.mark.parametrize("normalize_value", [False, True])
def test_value_normalisation_lets_the_critic_reach_returns_in_the_thousands(
    normalize_value,
) -> None:
    torch.manual_seed(0)
    model = ActorCritic(StateInput(3), 2, hidden=(32, 32), normalize_value=normalize_value)
    cfg = PPOConfig(epochs=5, num_minibatches=2)
    ppo = PPO(model, cfg, total_iterations=40, learning_rate=3e-3)
    for _ in range(40):
        storage = _value_rollout(model, steps=8, envs=16)
        ppo.update(storage)
    storage = _value_rollout(model, steps=8, envs=16)
    obs = {"state": storage.obs["state"].reshape(-1, 3)}
    with torch.no_grad():
        error = (model.value(obs) - storage.returns.reshape(-1)).pow(2).mean().sqrt().item()
    if normalize_value:  # the critic climbs at most clip_coef (0.1) standard deviations a step
        assert error < 60.0  # of returns 1000 +- 100
    else:  # the grad-norm clip and Adam's step bound how far the raw critic's output moves
        assert error > 800.0


def test_an_infinite_gradient_of_a_finite_loss_stops_before_the_step() -> None:
    torch.manual_seed(0)
    model = ActorCritic(StateInput(3), action_dim=2)
    storage = _value_rollout(model)
    before = {k: v.clone() for k, v in model.state_dict().items()}
    model.critic[0].weight.register_hook(lambda grad: grad * float("inf"))
    ppo = PPO(model, PPOConfig(epochs=1, num_minibatches=1), total_iterations=1)
    with pytest.raises(NonFiniteLossError, match="non-finite gradient norm .* was finite"):
        ppo.update(storage)
    assert all(torch.equal(model.state_dict()[k], v) for k, v in before.items())

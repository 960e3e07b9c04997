"""The SAC update: squashed-Gaussian log-prob, target update, temperature sign, and one whole
update against a plain autograd + ``torch.optim.Adam`` reference."""

from __future__ import annotations

import copy
import math

import pytest
import torch
import torch.nn.functional as F  # noqa: N812
from torch.distributions import Normal, TanhTransform, TransformedDistribution

from ballplate.training.sac import (
    Actor,
    Critic,
    SACHyper,
    actor_sample,
    build_state,
    mlp,
    sac_update,
)

OBS_DIM, ACT_DIM, HIDDEN, BATCH = 8, 2, (32, 32), 64


def _state(seed: int = 0, initial_alpha: float = 0.5):
    torch.manual_seed(seed)
    actor = Actor(OBS_DIM, ACT_DIM, HIDDEN, torch.ones(OBS_DIM), 0.1)
    critics = [Critic(OBS_DIM, ACT_DIM, HIDDEN) for _ in range(4)]
    return actor, critics, build_state(actor, *critics, initial_alpha=initial_alpha)


def _hyper(**changes) -> SACHyper:
    values = dict(gamma=0.99, tau=0.005, actor_lr=3e-4, critic_lr=3e-4, alpha_lr=3e-4,
                  adam_eps=1e-8, target_entropy=-2.0, log_std_min=-20.0, log_std_max=2.0)
    values.update(changes)
    return SACHyper(**values)


def _batch(seed: int = 1):
    g = torch.Generator().manual_seed(seed)
    return (torch.randn(BATCH, OBS_DIM, generator=g),
            torch.rand(BATCH, ACT_DIM, generator=g) * 2 - 1,
            torch.randn(BATCH, generator=g),
            torch.randn(BATCH, OBS_DIM, generator=g),
            (torch.rand(BATCH, generator=g) < 0.1).float(),
            torch.randn(2, BATCH, ACT_DIM, generator=g))


def test_log_prob_matches_torch_distributions_tanh_transform():
    actor, _, state = _state()
    obs = torch.randn(512, OBS_DIM)
    noise = torch.randn(512, ACT_DIM)
    action, log_prob = actor_sample(state.actor, obs, noise)
    mean, log_std = mlp(state.actor, obs).chunk(2, dim=-1)
    dist = TransformedDistribution(Normal(mean, log_std.clamp(-20, 2).exp()),
                                   [TanhTransform(cache_size=1)])
    z = mean + log_std.clamp(-20, 2).exp() * noise
    assert torch.allclose(action, torch.tanh(z))
    reference = dist.log_prob(torch.tanh(z)).sum(-1)
    # The only difference is the +1e-6 inside log(1 - a² + 1e-6): tiny for unsaturated actions.
    unsaturated = (action.abs() < 0.99).all(-1)
    assert unsaturated.sum() > 400
    assert torch.allclose(log_prob[unsaturated], reference[unsaturated], atol=1e-3)


def test_log_std_is_clipped_to_the_configured_range():
    _, _, state = _state()
    obs = torch.randn(16, OBS_DIM)
    state.actor[-2][ACT_DIM:] = 0.0
    # Bias of the log-std head far below the clip: the density is that of σ = e^-5.
    state.actor[-1][ACT_DIM:] = -50.0
    noise = torch.zeros(16, ACT_DIM)
    _, log_prob = actor_sample(state.actor, obs, noise, log_std_min=-5.0, log_std_max=2.0)
    mean, _ = mlp(state.actor, obs).chunk(2, dim=-1)
    a = torch.tanh(mean)
    expected = (5.0 - 0.5 * math.log(2 * math.pi) - torch.log(1 - a**2 + 1e-6)).sum(-1)
    assert torch.allclose(log_prob, expected, atol=1e-4)


def test_targets_move_by_tau_towards_the_updated_critics():
    _, _, state = _state()
    targets_before = [t.clone() for t in state.q1_target + state.q2_target]
    tau = 0.05
    sac_update(state, *_batch(), hp=_hyper(tau=tau))
    for before, after, online in zip(targets_before, state.q1_target + state.q2_target,
                                     state.q1 + state.q2, strict=True):
        assert torch.allclose(after, (1 - tau) * before + tau * online, atol=1e-7)
        assert not torch.equal(after, before)


# σ = e^-6 is far below the target entropy −2; σ = 1 around a zero mean is far above it (a
# much wider σ would not do: tanh squashes it onto ±1, which has low entropy).
@pytest.mark.parametrize(("log_std_bias", "direction"), [(-6.0, +1), (0.0, -1)])
def test_temperature_rises_when_entropy_is_below_target_and_falls_above(log_std_bias,
                                                                        direction):
    _, _, state = _state()
    state.actor[-2].zero_()  # output layer: weights off, biases set μ = 0 and σ everywhere
    state.actor[-1][:ACT_DIM] = 0.0
    state.actor[-1][ACT_DIM:] = log_std_bias
    log_alpha_before = state.log_alpha.item()
    losses = sac_update(state, *_batch(), hp=_hyper(target_entropy=-2.0))
    change = state.log_alpha.item() - log_alpha_before
    assert change * direction > 0
    # α = e^(log α) is returned as the 4th figure (before this step's change).
    assert math.isclose(losses[3].item(), math.exp(log_alpha_before), rel_tol=1e-6)


def _reference_update(actor, critics, log_alpha, batch, hp: SACHyper):
    """SAC written the ordinary way: modules, autograd, torch.optim.Adam (SB3's order)."""
    obs, actions, rewards, next_obs, terminated, noise = batch
    q1, q2, q1_t, q2_t = critics
    for net in (actor, q1, q2):
        net.requires_grad_(True)
    log_alpha = log_alpha.clone().requires_grad_(True)
    opt_actor = torch.optim.Adam(actor.parameters(), lr=hp.actor_lr, eps=hp.adam_eps)
    opt_critic = torch.optim.Adam([*q1.parameters(), *q2.parameters()], lr=hp.critic_lr,
                                  eps=hp.adam_eps)
    opt_alpha = torch.optim.Adam([log_alpha], lr=hp.alpha_lr, eps=hp.adam_eps)
    alpha = log_alpha.detach().exp()

    def sample(o, eps):
        mean, log_std = actor.net(o).chunk(2, -1)
        log_std = log_std.clamp(hp.log_std_min, hp.log_std_max)
        dist = Normal(mean, log_std.exp())
        z = mean + log_std.exp() * eps
        a = torch.tanh(z)
        return a, (dist.log_prob(z) - torch.log(1 - a**2 + 1e-6)).sum(-1)

    with torch.no_grad():
        na, nlp = sample(next_obs, noise[0])
        x = torch.cat([next_obs, na], -1)
        nq = torch.min(q1_t.net(x), q2_t.net(x)).squeeze(-1)
        y = rewards + hp.gamma * (1 - terminated) * (nq - alpha * nlp)
    x = torch.cat([obs, actions], -1)
    critic_loss = 0.5 * (F.mse_loss(q1.net(x).squeeze(-1), y)
                         + F.mse_loss(q2.net(x).squeeze(-1), y))
    opt_critic.zero_grad()
    critic_loss.backward()
    opt_critic.step()

    a, lp = sample(obs, noise[1])
    x = torch.cat([obs, a], -1)
    actor_loss = (alpha * lp - torch.min(q1.net(x), q2.net(x)).squeeze(-1)).mean()
    opt_actor.zero_grad()
    actor_loss.backward()
    opt_actor.step()

    alpha_loss = -(log_alpha * (lp.detach() + hp.target_entropy)).mean()
    opt_alpha.zero_grad()
    alpha_loss.backward()
    opt_alpha.step()
    with torch.no_grad():
        for t, s in zip([*q1_t.parameters(), *q2_t.parameters()],
                        [*q1.parameters(), *q2.parameters()], strict=True):
            t.lerp_(s, hp.tau)
    return critic_loss.item(), actor_loss.item(), alpha_loss.item(), log_alpha.item()


def test_one_update_matches_a_plain_autograd_and_torch_adam_reference():
    actor, critics, state = _state(initial_alpha=0.3)
    ref_actor, ref_critics = copy.deepcopy(actor), [copy.deepcopy(c) for c in critics]
    ref_log_alpha = state.log_alpha.clone()
    batch = _batch()
    hp = _hyper()
    losses = sac_update(state, *batch, hp=hp)
    ref = _reference_update(ref_actor, ref_critics, ref_log_alpha, batch, hp)
    assert losses[:3].tolist() == pytest.approx(ref[:3], rel=1e-5, abs=1e-6)
    assert state.log_alpha.item() == pytest.approx(ref[3], abs=1e-7)
    for mine, theirs in ((actor, ref_actor), *zip(critics, ref_critics, strict=True)):
        for p, q in zip(mine.parameters(), theirs.parameters(), strict=True):
            assert torch.allclose(p, q.detach(), atol=2e-6), "weights differ after one update"


def test_bf16_update_stays_float32_and_close_to_the_float32_update():
    """bf16_matmuls changes only the hidden layers' arithmetic: the weights, moments and losses
    stay float32, and one update moves the weights as the float32 update does, to bf16's
    precision (2^-8 relative on the hidden activations)."""
    _, _, s32 = _state(seed=5)
    _, _, s16 = _state(seed=5)
    batch = _batch()
    losses32 = sac_update(s32, *batch, _hyper())
    losses16 = sac_update(s16, *batch, _hyper(bf16=True))
    assert all(p.dtype == torch.float32 for p in s16.actor + s16.q1 + s16.critic_opt.v)
    assert losses16.dtype == torch.float32
    torch.testing.assert_close(losses16, losses32, rtol=0.05, atol=0.05)
    _, _, s0 = _state(seed=5)
    for before, p32, p16 in zip(s0.actor + s0.q1, s32.actor + s32.q1, s16.actor + s16.q1,
                                strict=True):
        step32, step16 = p32 - before, p16 - before
        # Adam's first step is ±lr per weight wherever the gradient is not tiny: the bf16 step
        # has the float32 step's sign almost everywhere.
        agree = (torch.sign(step32) == torch.sign(step16)).float().mean()
        assert agree > 0.9, agree

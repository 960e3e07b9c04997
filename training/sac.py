"""Soft Actor-Critic: the networks, the squashed Gaussian policy and the whole update.

Read :func:`sac_update` top to bottom: it is the algorithm (Haarnoja et al. 2018, "Soft
Actor-Critic Algorithms and Applications", arXiv:1812.05905), written as one pure function of
plain tensors, so that ``torch.compile`` can turn critic, actor, temperature and target updates
into a single graph. On this 2-core CPU that was what made updates ~2× faster than
Stable-Baselines3 (``docs/RESULTS.md``); a module-and-optimizer version keeps the backward passes
and the optimiser loops eager and was not.

Parameters are the ``nn.Module`` tensors themselves (gradients off): the update writes into them
in place, so :class:`Actor` always holds the current weights for acting, checkpoints and export.
Actions inside SAC are normalised to (-1, 1); the environment's bound scales them outside.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F  # noqa: N812  (the PyTorch convention)
from torch import nn

from ballplate.training.symmetry import mirror_group

__all__ = [
    "Actor",
    "AdamState",
    "Critic",
    "SACHyper",
    "SACState",
    "actor_sample",
    "adam_",
    "build_state",
    "mlp",
    "sac_update",
]

LOG_PROB_EPS = 1e-6
"""Keeps log(1 − a² + ε) finite when tanh saturates (the original design's constant)."""
_HALF_LOG_2PI = 0.5 * math.log(2.0 * math.pi)


def _mlp_module(in_dim: int, out_dim: int, hidden_sizes: tuple[int, ...]) -> nn.Sequential:
    layers: list[nn.Module] = []
    for width in hidden_sizes:
        layers += [nn.Linear(in_dim, width), nn.ReLU()]
        in_dim = width
    layers.append(nn.Linear(in_dim, out_dim))
    return nn.Sequential(*layers)


class Actor(nn.Module):
    """Policy network 8 → 256 → 256 → 2·action_dim (mean and log-std of a Gaussian).

    ``forward`` is the deterministic policy used at test time and in the ONNX export: the
    observation is normalised with fixed scales, the action is ``tanh(mean) · action_bound``.
    With ``mirror_symmetric`` it is that action averaged over the plate's four mirror images
    (:func:`ballplate.training.symmetry.mirror_group`: each image's observation through the
    network, its
    action mirrored back), so the policy is exactly mirror-symmetric: a ball at rest on the
    level plate's centre gets zero action, whatever small bias the network learned. Training's
    stochastic policy (:func:`actor_sample`) does not use it.
    """

    def __init__(self, obs_dim: int, action_dim: int, hidden_sizes: tuple[int, ...],
                 obs_scale: torch.Tensor, action_bound: float,
                 mirror_symmetric: bool = False, base: nn.Module | None = None,
                 output_bound: float | None = None, blend: bool = False) -> None:
        super().__init__()
        self.obs_dim, self.action_dim = obs_dim, action_dim
        self.net = _mlp_module(obs_dim, 2 * action_dim, hidden_sizes)
        self.register_buffer("obs_scale", torch.as_tensor(obs_scale, dtype=torch.float32))
        self.action_bound = float(action_bound)
        self.base = base
        """``None``, or a residual policy's base (:class:`ballplate.training.residual.LQRBase`):
        the action is then ``base(obs) + gate(obs) · residual`` and ``action_bound`` bounds
        the residual."""
        self.output_bound = float(action_bound if output_bound is None else output_bound)
        """The environment's action bound (the deterministic policy is clipped to it)."""
        self.blend = bool(blend)
        """With a base: the deterministic policy is ``base + gate · (actor − base)`` (the
        actor itself where the gate is 1, the LQR alone at rest); training explores with the
        plain actor, whose actions are ``action · action_bound``."""
        self.mirror_symmetric = bool(mirror_symmetric)
        if self.mirror_symmetric:
            obs_signs, action_signs = mirror_group(obs_dim)
            # Not persistent: the weights file is the same with or without symmetrisation.
            self.register_buffer("mirror_obs", obs_signs, persistent=False)
            self.register_buffer("mirror_action", action_signs, persistent=False)

    def params(self) -> list[torch.Tensor]:
        """The weights as a flat list ``[w1, b1, w2, b2, ...]`` (what :func:`mlp` takes)."""
        return [p for layer in self.net if isinstance(layer, nn.Linear)
                for p in (layer.weight, layer.bias)]

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        if not self.mirror_symmetric:
            mean, _ = self.net(obs / self.obs_scale).chunk(2, dim=-1)
            learned = torch.tanh(mean) * self.action_bound
        else:
            images = obs.unsqueeze(-2) * self.mirror_obs  # [..., 4, obs_dim]
            mean, _ = self.net(images / self.obs_scale).chunk(2, dim=-1)
            learned = (torch.tanh(mean) * self.mirror_action).mean(dim=-2) * self.action_bound
        if self.base is None:
            return learned
        if self.blend:
            base, gate = self.base(obs)
            return base + gate * (learned - base)
        return self.env_action(obs, learned / self.action_bound)

    def env_action(self, obs: torch.Tensor, normalised: torch.Tensor) -> torch.Tensor:
        """The environment's action (radians) for SAC's normalised action in (-1, 1): the
        action itself times the bound, or for a residual policy the base action plus the gated
        residual."""
        if self.base is None or self.blend:
            return normalised * self.action_bound
        base, gate = self.base(obs)
        return base + gate * normalised * self.action_bound


class Critic(nn.Module):
    """Q network (8 + 2) → 256 → 256 → 1 on the normalised observation and normalised action."""

    def __init__(self, obs_dim: int, action_dim: int, hidden_sizes: tuple[int, ...]) -> None:
        super().__init__()
        self.net = _mlp_module(obs_dim + action_dim, 1, hidden_sizes)

    def params(self) -> list[torch.Tensor]:
        """The weights as a flat list ``[w1, b1, w2, b2, ...]``."""
        return [p for layer in self.net if isinstance(layer, nn.Linear)
                for p in (layer.weight, layer.bias)]


def mlp(params: list[torch.Tensor], x: torch.Tensor, bf16: bool = False) -> torch.Tensor:
    """The MLP of ``params = [w1, b1, ..., w_out, b_out]``: ReLU between layers, linear out.

    With ``bf16`` the hidden layers compute in bfloat16 (AMX on this CPU: ~1.5× faster
    updates) and the output layer in float32, so Q-values and action means keep float32
    resolution; weights and their gradients stay float32.
    """
    if bf16:
        x = x.to(torch.bfloat16)
        for i in range(0, len(params) - 2, 2):
            x = torch.relu(F.linear(x, params[i].to(torch.bfloat16),
                                    params[i + 1].to(torch.bfloat16)))
        return F.linear(x.float(), params[-2], params[-1])
    for i in range(0, len(params) - 2, 2):
        x = torch.relu(F.linear(x, params[i], params[i + 1]))
    return F.linear(x, params[-2], params[-1])


def actor_sample(actor: list[torch.Tensor], obs_n: torch.Tensor, noise: torch.Tensor,
                 log_std_min: float = -20.0, log_std_max: float = 2.0,
                 bf16: bool = False) -> tuple[torch.Tensor, torch.Tensor]:
    """Reparameterised sample ``a = tanh(μ + σ·ε)`` in (-1, 1) and its log-probability.

    ``obs_n`` is the normalised observation, ``noise`` is ε ~ N(0, I) of the action's shape.
    The density is the Gaussian's of ``z = μ + σ·ε`` (written out: (z − μ)/σ is ε) corrected for
    the tanh by log(1 − a² + 1e-6), as in the original design.
    """
    mean, log_std = mlp(actor, obs_n, bf16).chunk(2, dim=-1)
    log_std = log_std.clamp(log_std_min, log_std_max)
    action = torch.tanh(mean + log_std.exp() * noise)
    log_prob = (-0.5 * noise.square() - log_std - _HALF_LOG_2PI
                - torch.log(1.0 - action.square() + LOG_PROB_EPS)).sum(-1)
    return action, log_prob


@dataclass
class AdamState:
    """First and second moments and the step count of one Adam optimiser."""

    m: list[torch.Tensor]
    v: list[torch.Tensor]
    step: torch.Tensor

    @classmethod
    def zeros_like(cls, params: list[torch.Tensor]) -> AdamState:
        return cls([torch.zeros_like(p) for p in params], [torch.zeros_like(p) for p in params],
                   torch.zeros((), dtype=params[0].dtype))


def adam_(params: list[torch.Tensor], grads: list[torch.Tensor], opt: AdamState, lr: float,
          eps: float, betas: tuple[float, float] = (0.9, 0.999)) -> None:
    """One Adam step (Kingma & Ba 2015, as ``torch.optim.Adam``), in place."""
    b1, b2 = betas
    opt.step += 1
    bias1 = 1 - b1 ** opt.step
    bias2_sqrt = (1 - b2 ** opt.step).sqrt()
    for p, g, m, v in zip(params, grads, opt.m, opt.v, strict=True):
        m.lerp_(g, 1 - b1)
        v.mul_(b2).addcmul_(g, g, value=1 - b2)
        p.sub_(lr * (m / bias1) / (v.sqrt() / bias2_sqrt + eps))


@dataclass(frozen=True)
class SACHyper:
    """The constants of one update (baked into the compiled graph)."""

    gamma: float
    tau: float
    actor_lr: float
    critic_lr: float
    alpha_lr: float
    adam_eps: float
    target_entropy: float
    log_std_min: float
    log_std_max: float
    bf16: bool = False
    """Hidden-layer matmuls in bfloat16 (see :func:`mlp`)."""


@dataclass
class SACState:
    """Everything an update reads and writes: weights, targets, temperature, optimiser moments."""

    actor: list[torch.Tensor]
    q1: list[torch.Tensor]
    q2: list[torch.Tensor]
    q1_target: list[torch.Tensor]
    q2_target: list[torch.Tensor]
    log_alpha: torch.Tensor
    obs_scale: torch.Tensor
    actor_opt: AdamState
    critic_opt: AdamState
    alpha_opt: AdamState


def sac_update(s: SACState, obs: torch.Tensor, actions: torch.Tensor, rewards: torch.Tensor,
               next_obs: torch.Tensor, terminated: torch.Tensor, noise: torch.Tensor,
               hp: SACHyper) -> torch.Tensor:
    """One SAC gradient step on a batch, in place. Returns [critic, actor, alpha loss, alpha].

    ``noise`` is ε ~ N(0, I) of shape (2, batch, action_dim): the first for the next action of
    the Bellman target, the second for the actor's reparameterised action. ``terminated`` is 1
    where the ball left the plate (no bootstrap); time-limit ends still bootstrap.
    """
    obs, next_obs = obs / s.obs_scale, next_obs / s.obs_scale
    alpha = s.log_alpha.exp()

    # Critics: regress both Q's onto r + γ (min Q_target(s', a') − α log π(a'|s')), a' ~ π(s').
    next_a, next_log_prob = actor_sample(s.actor, next_obs, noise[0],
                                         hp.log_std_min, hp.log_std_max, hp.bf16)
    next_in = torch.cat([next_obs, next_a], dim=-1)
    next_q = torch.min(mlp(s.q1_target, next_in, hp.bf16),
                       mlp(s.q2_target, next_in, hp.bf16)).squeeze(-1)
    target = rewards + hp.gamma * (1.0 - terminated) * (next_q - alpha * next_log_prob)

    def critic_loss_fn(q1: list[torch.Tensor], q2: list[torch.Tensor]) -> torch.Tensor:
        x = torch.cat([obs, actions], dim=-1)
        return 0.5 * (F.mse_loss(mlp(q1, x, hp.bf16).squeeze(-1), target)
                      + F.mse_loss(mlp(q2, x, hp.bf16).squeeze(-1), target))

    (g_q1, g_q2), critic_loss = torch.func.grad_and_value(critic_loss_fn, argnums=(0, 1))(
        s.q1, s.q2)
    adam_(s.q1 + s.q2, g_q1 + g_q2, s.critic_opt, hp.critic_lr, hp.adam_eps)

    # Actor: minimise α log π(a|s) − min Q(s, a) through a = tanh(μ + σ ε). The critics are
    # closed-over constants here, so no gradient is wasted on their weights.
    def actor_loss_fn(actor: list[torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        a, log_prob = actor_sample(actor, obs, noise[1], hp.log_std_min, hp.log_std_max,
                                   hp.bf16)
        x = torch.cat([obs, a], dim=-1)
        q = torch.min(mlp(s.q1, x, hp.bf16), mlp(s.q2, x, hp.bf16)).squeeze(-1)
        return (alpha * log_prob - q).mean(), log_prob

    g_actor, (actor_loss, log_prob) = torch.func.grad_and_value(actor_loss_fn, has_aux=True)(
        s.actor)
    adam_(s.actor, g_actor, s.actor_opt, hp.actor_lr, hp.adam_eps)

    # Temperature: J(α) = E[−log α (log π + H̄)]; its gradient in log α is −E[log π + H̄], so α
    # grows when the entropy −log π falls below the target H̄ and shrinks when it is above.
    entropy_gap = (log_prob + hp.target_entropy).mean()
    alpha_loss = -s.log_alpha * entropy_gap
    adam_([s.log_alpha], [-entropy_gap], s.alpha_opt, hp.alpha_lr, hp.adam_eps)

    # Targets: Polyak averaging, θ' ← (1 − τ) θ' + τ θ.
    torch._foreach_lerp_(s.q1_target + s.q2_target, s.q1 + s.q2, hp.tau)
    return torch.stack([critic_loss, actor_loss, alpha_loss, alpha])


def build_state(actor: Actor, q1: Critic, q2: Critic, q1_target: Critic, q2_target: Critic,
                initial_alpha: float) -> SACState:
    """Wrap freshly built networks into an update state (weights become gradient-free)."""
    for net in (actor, q1, q2, q1_target, q2_target):
        net.requires_grad_(False)
    q1_target.load_state_dict(q1.state_dict())
    q2_target.load_state_dict(q2.state_dict())
    log_alpha = torch.tensor(math.log(initial_alpha), dtype=torch.float32,
                             device=actor.obs_scale.device)
    return SACState(
        actor=actor.params(), q1=q1.params(), q2=q2.params(),
        q1_target=q1_target.params(), q2_target=q2_target.params(),
        log_alpha=log_alpha, obs_scale=actor.obs_scale,
        actor_opt=AdamState.zeros_like(actor.params()),
        critic_opt=AdamState.zeros_like(q1.params() + q2.params()),
        alpha_opt=AdamState.zeros_like([log_alpha]),
    )

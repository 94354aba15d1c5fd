"""Encoders phi(s, a), psi(g), the critic energy, and the actors (tanh-Gaussian, categorical)."""

from __future__ import annotations

from typing import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp


class MLP(nn.Module):
    hidden: Sequence[int]
    out: int
    layer_norm: bool = False

    @nn.compact
    def __call__(self, x):
        for h in self.hidden:
            x = nn.Dense(h, kernel_init=nn.initializers.lecun_uniform())(x)
            if self.layer_norm:
                x = nn.LayerNorm()(x)
            x = nn.swish(x)
        return nn.Dense(self.out, kernel_init=nn.initializers.lecun_uniform())(x)


def _part_init(fan_in_part: int, fan_in_total: int):
    """LeCun-uniform for one block of a layer's input, scaled as if the whole input went through one
    Dense layer (variance 1 / fan_in_total): splitting the layer leaves its initial scale alone."""
    return nn.initializers.variance_scaling(fan_in_part / fan_in_total, "fan_in", "uniform")


class SAEncoder(nn.Module):
    """phi(s, a): an MLP on [s, a] whose first layer is written W_s s + W_a a + b.

    The same function as a Dense layer on the concatenation, but the state part is computed once
    and shared by every action: a discrete actor's exact expectation needs phi(s, a) for all A
    actions, and the first layer (wide for grid observations) then costs one pass, not A."""
    hidden: Sequence[int]
    out: int
    obs_dim: int
    action_dim: int
    layer_norm: bool = False

    def setup(self):
        n = self.obs_dim + self.action_dim
        self.state_in = nn.Dense(self.hidden[0], kernel_init=_part_init(self.obs_dim, n))
        self.action_in = nn.Dense(self.hidden[0], use_bias=False, kernel_init=_part_init(self.action_dim, n))
        self.layers = [nn.Dense(h, kernel_init=nn.initializers.lecun_uniform()) for h in self.hidden[1:]]
        self.norms = [nn.LayerNorm() for _ in self.hidden] if self.layer_norm else []
        self.head = nn.Dense(self.out, kernel_init=nn.initializers.lecun_uniform())

    def _tail(self, h):
        for i in range(len(self.hidden)):
            if i > 0:
                h = self.layers[i - 1](h)
            if self.layer_norm:
                h = self.norms[i](h)
            h = nn.swish(h)
        return self.head(h)

    def __call__(self, obs, action):
        return self._tail(self.state_in(obs) + self.action_in(action))

    def all_actions(self, obs):
        """phi(s, a) for every one-hot action: (K, obs_dim) -> (K, A, out)."""
        ha = self.action_in(jnp.eye(self.action_dim, dtype=obs.dtype))
        return self._tail(self.state_in(obs)[:, None, :] + ha[None, :, :])


class HeadsEncoder(nn.Module):
    """phi(s, a) for a finite action set: an MLP trunk on s and one linear head per action,
    phi(s, a) = W_a h(s) + b_a (the layout of a DQN's output layer, with a vector per action).

    In :class:`SAEncoder` the action enters as one additive input among many, and a critic trained
    on a gridworld learned mostly the action's average effect (one action ranked first in every
    state); here every action reads the whole state representation through its own weights."""
    hidden: Sequence[int]
    out: int
    action_dim: int
    layer_norm: bool = False

    def setup(self):
        self.trunk = [nn.Dense(h, kernel_init=nn.initializers.lecun_uniform()) for h in self.hidden]
        self.norms = [nn.LayerNorm() for _ in self.hidden] if self.layer_norm else []
        self.head = nn.Dense(self.action_dim * self.out, kernel_init=nn.initializers.lecun_uniform())

    def all_actions(self, obs):
        """phi(s, a) for every action: (K, obs_dim) -> (K, A, out)."""
        h = obs
        for i, layer in enumerate(self.trunk):
            h = layer(h)
            if self.layer_norm:
                h = self.norms[i](h)
            h = nn.swish(h)
        return self.head(h).reshape(obs.shape[:-1] + (self.action_dim, self.out))

    def __call__(self, obs, action):
        """``action`` one-hot (or any weights over actions): the matching mix of the heads."""
        return jnp.einsum("...a,...ad->...d", action, self.all_actions(obs))


class Critic(nn.Module):
    """Two encoders; the critic is energy(phi(s, a), psi(g)). Kept in one module so one
    parameter tree and one optimiser serve both, as in the CRL papers."""
    hidden: Sequence[int]
    repr_dim: int
    obs_dim: int
    action_dim: int
    layer_norm: bool = False
    sa_encoder: str = "concat"   # "concat" (SAEncoder) or "heads" (HeadsEncoder, finite actions only)

    def setup(self):
        if self.sa_encoder == "heads":
            self.phi = HeadsEncoder(self.hidden, self.repr_dim, self.action_dim, self.layer_norm)
        else:
            self.phi = SAEncoder(self.hidden, self.repr_dim, self.obs_dim, self.action_dim, self.layer_norm)
        self.psi = MLP(self.hidden, self.repr_dim, self.layer_norm)

    def __call__(self, obs, action, goal):
        return self.encode_sa(obs, action), self.encode_g(goal)

    def encode_sa(self, obs, action):
        return self.phi(obs, action)

    def encode_sa_all(self, obs):
        """phi(s, a) of every one-hot action: (K, obs_dim) -> (K, A, repr_dim)."""
        return self.phi.all_actions(obs)

    def encode_g(self, goal):
        return self.psi(goal)


def energy(sa_repr, g_repr, kind: str):
    """Pairwise critic values: (K, d) x (M, d) -> (K, M) logits matrix."""
    if kind == "dot":
        return sa_repr @ g_repr.T
    if kind == "l2":
        # -||phi - psi||_2 via |a|^2 + |b|^2 - 2 a.b: one matmul instead of a K x M x d tensor
        # (half the update's cost at K = 256). Clamped at 0 against rounding; the epsilon keeps the
        # gradient finite at zero distance.
        d2 = (jnp.sum(sa_repr ** 2, -1)[:, None] + jnp.sum(g_repr ** 2, -1)[None, :]
              - 2.0 * sa_repr @ g_repr.T)
        return -jnp.sqrt(jnp.maximum(d2, 0.0) + 1e-12)
    raise ValueError(f"unknown energy {kind}")


def paired_energy(sa_repr, g_repr, kind: str):
    """Row-wise critic values f(s_i, a_i, g_i): (K, d) x (K, d) -> (K,)."""
    if kind == "dot":
        return jnp.sum(sa_repr * g_repr, -1)
    if kind == "l2":
        return -jnp.sqrt(jnp.sum((sa_repr - g_repr) ** 2, -1) + 1e-12)
    raise ValueError(f"unknown energy {kind}")


LOG_STD_MIN, LOG_STD_MAX = -5.0, 2.0


class GaussianActor(nn.Module):
    """pi(a | s, g): a tanh-squashed Gaussian."""
    hidden: Sequence[int]
    action_dim: int

    @nn.compact
    def __call__(self, obs, goal):
        out = MLP(self.hidden, 2 * self.action_dim)(jnp.concatenate([obs, goal], -1))
        mean, log_std = jnp.split(out, 2, -1)
        # Squash log_std smoothly into its range (as in Brax's SAC) instead of clipping gradients away.
        log_std = LOG_STD_MIN + 0.5 * (LOG_STD_MAX - LOG_STD_MIN) * (jnp.tanh(log_std) + 1.0)
        return mean, log_std


def gaussian_sample(mean, log_std, key):
    """Reparameterised tanh-Gaussian sample and its log-probability (with the tanh correction)."""
    std = jnp.exp(log_std)
    u = mean + std * jax.random.normal(key, mean.shape)
    # The Gaussian's log-density written out, and log|d tanh(u)/du| = 2 (log 2 - u - softplus(-2u)),
    # numerically stable, as Brax's TanhBijector. Brax's NormalTanhDistribution scales std by a
    # softplus, not this actor's bounded log-std, and importing Brax loads MuJoCo into every run;
    # jax.scipy.stats.norm.logpdf is the same function in another float order, which changes runs.
    logp = jnp.sum(-0.5 * ((u - mean) / std) ** 2 - log_std - 0.5 * jnp.log(2 * jnp.pi), -1)
    logp -= jnp.sum(2.0 * (jnp.log(2.0) - u - jax.nn.softplus(-2.0 * u)), -1)
    return jnp.tanh(u), logp


class CategoricalActor(nn.Module):
    """pi(a | s, g) over a finite action set: returns logits.

    ``logit_cap`` (if set) soft-caps the logits, cap * tanh(l / cap), so no action's probability
    falls below exp(-2 cap) / A. Uncapped, Adam keeps growing the logits of a policy that is
    already one-hot (its steps do not shrink with the gradient) until softmax underflows and the
    policy never tries another action in that state again."""
    hidden: Sequence[int]
    num_actions: int
    logit_cap: float | None = None

    @nn.compact
    def __call__(self, obs, goal):
        logits = MLP(self.hidden, self.num_actions)(jnp.concatenate([obs, goal], -1))
        if self.logit_cap is not None:
            logits = self.logit_cap * jnp.tanh(logits / self.logit_cap)
        return logits

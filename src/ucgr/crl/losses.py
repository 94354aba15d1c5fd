"""Contrastive RL objectives, as pure functions of parameters and a batch (no networks built here).

Critic: forward InfoNCE over the rows of the K x K logits matrix plus the squared-logsumexp
regulariser (paper eq. 4-6, squared as in the original CRL code). Actor: maximise the critic at
the policy's action (eq. 7) plus a SAC entropy bonus with a learned temperature.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def infonce_loss(logits, logsumexp_coef):
    """logits[i, j] = f(s_i, a_i, g_j+); the diagonal holds the positives.

    Returns (loss, aux). aux keeps the logits' column logsumexps: UCGR's MinLSE scores of the
    batch's positive goals, so goal selection needs no second forward pass.
    """
    row_lse = jax.nn.logsumexp(logits, axis=1)
    nce = jnp.mean(row_lse - jnp.diag(logits))
    reg = logsumexp_coef * jnp.mean(row_lse ** 2)
    k = logits.shape[0]
    aux = {
        "critic_nce": nce,
        "critic_reg": reg,
        "logits_pos": jnp.mean(jnp.diag(logits)),
        "logits_neg": (jnp.sum(logits) - jnp.trace(logits)) / (k * (k - 1)),
        "accuracy": jnp.mean(jnp.argmax(logits, axis=1) == jnp.arange(k)),
        "column_lse": jax.nn.logsumexp(logits, axis=0),
    }
    return nce + reg, aux


def continuous_actor_loss(q, logp, alpha):
    """Reparameterised SAC-style actor loss for sampled actions: E[alpha log pi - f]."""
    return jnp.mean(alpha * logp - q)


def discrete_actor_loss(q_all, logits_pi, alpha):
    """Exact expectation over a finite action set.

    q_all: (K, A) critic values of every action; logits_pi: (K, A) policy logits.
    Returns (loss, entropy per row).
    """
    logp = jax.nn.log_softmax(logits_pi, -1)
    p = jnp.exp(logp)
    entropy = -jnp.sum(p * logp, -1)
    loss = jnp.mean(jnp.sum(p * (-q_all), -1) - alpha * entropy)
    return loss, entropy


def alpha_loss(log_alpha, entropy, target_entropy):
    """Temperature loss: raise alpha when the policy's entropy is below target, lower it above.

    ``entropy`` is -log pi(a|s,g) of samples (continuous) or the exact entropy (discrete).
    """
    return jnp.exp(log_alpha) * jnp.mean(jax.lax.stop_gradient(entropy - target_entropy))

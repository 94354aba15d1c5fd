"""Contrastive RL objectives, as pure functions of parameters and a batch (no networks built here).

Critic: forward InfoNCE over the rows of the K x K logits matrix plus the squared-logsumexp
regulariser (paper eq. 4-6, squared as in the original CRL code). Actor: maximise the critic at
the policy's action (eq. 7) plus a SAC entropy bonus with a learned temperature.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def infonce_loss(logits, logsumexp_coef, direction: str = "forward"):
    """logits[i, j] = f(s_i, a_i, g_j+); the diagonal holds the positives.

    ``direction``: "forward" is eq. 5, a softmax over goals for each state-action row. It fixes f
    only up to a term c(s, a) (the regulariser pins it softly), and c(s, a) shifts the actions'
    ranking. "symmetric" averages it with the softmax over state-action pairs for each goal
    column, which leaves only a constant free.

    Returns (loss, aux). aux keeps the logits' column logsumexps: UCGR's MinLSE scores of the
    batch's positive goals, so goal selection needs no second forward pass.
    """
    k = logits.shape[0]
    row_lse = jax.nn.logsumexp(logits, axis=1)
    col_lse = jax.nn.logsumexp(logits, axis=0)
    diag = jnp.diag(logits)
    # optax.softmax_cross_entropy_with_integer_labels(logits, positives) is the same function, but
    # it computes its own logsumexp: written from the row and column logsumexps the regulariser and
    # MinLSE need anyway, the loss stays one pass and today's runs repeat bit for bit
    nce = jnp.mean(row_lse - diag)
    if direction == "symmetric":
        nce = 0.5 * (nce + jnp.mean(col_lse - diag))
    elif direction != "forward":
        raise ValueError(f"unknown InfoNCE direction {direction}")
    reg = logsumexp_coef * jnp.mean(row_lse ** 2)
    aux = {
        "critic_nce": nce,
        "critic_reg": reg,
        "logits_pos": jnp.mean(diag),
        "logits_neg": (jnp.sum(logits) - jnp.trace(logits)) / (k * (k - 1)),
        "accuracy": jnp.mean(jnp.argmax(logits, axis=1) == jnp.arange(k)),
        "column_lse": col_lse,
    }
    return nce + reg, aux


def continuous_actor_loss(q, logp, alpha):
    """Reparameterised SAC-style actor loss for sampled actions: E[alpha log pi - f]."""
    return jnp.mean(alpha * logp - q)


def discrete_actor_loss(q_all, logits_pi, alpha, kind: str = "expected"):
    """Exact over a finite action set.

    q_all: (K, A) critic values of every action; logits_pi: (K, A) policy logits.
    ``kind="expected"``: E_pi[-f] - alpha H(pi), the expectation and entropy summed over actions.
    ``kind="target"``: the cross-entropy from the closed-form minimiser of that objective,
    softmax(f / alpha), to pi. Same minimiser; but the expected objective's gradient,
    pi (E_pi[f] - f), is exactly zero once pi is one-hot in float32, and a policy the critic has
    since overtaken never recovers (docs/decisions.md), while the cross-entropy's gradient,
    pi - softmax(f / alpha), is not.
    Returns (loss, entropy per row).
    """
    logp = jax.nn.log_softmax(logits_pi, -1)
    p = jnp.exp(logp)
    entropy = -jnp.sum(p * logp, -1)
    if kind == "expected":
        loss = jnp.mean(jnp.sum(p * (-q_all), -1) - alpha * entropy)
    elif kind == "target":
        target = jax.lax.stop_gradient(jax.nn.softmax(q_all / alpha, -1))
        loss = jnp.mean(-jnp.sum(target * logp, -1))
    else:
        raise ValueError(f"unknown discrete actor loss {kind}")
    return loss, entropy


def alpha_loss(log_alpha, entropy, target_entropy):
    """Temperature loss: raise alpha when the policy's entropy is below target, lower it above.

    ``entropy`` is -log pi(a|s,g) of samples (continuous) or the exact entropy (discrete).
    """
    return jnp.exp(log_alpha) * jnp.mean(jax.lax.stop_gradient(entropy - target_entropy))

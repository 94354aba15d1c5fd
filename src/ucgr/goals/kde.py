"""A Gaussian kernel density estimate in JAX, on standardised data (as MEGA fits scikit-learn's
KernelDensity after a StandardScaler). Densities are in standardised units."""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp


class KDE(NamedTuple):
    data: jax.Array   # (N, D) standardised samples
    mean: jax.Array   # (D,)
    std: jax.Array    # (D,)
    bandwidth: jax.Array


def fit(samples, bandwidth: float) -> KDE:
    mean = jnp.mean(samples, 0)
    # A constant dimension (e.g. zero velocity everywhere) must not divide by zero.
    std = jnp.std(samples, 0) + 1e-8
    return KDE((samples - mean) / std, mean, std, jnp.asarray(bandwidth, jnp.float32))


def log_density(kde: KDE, x, chunk_elems: int = 2 ** 20):
    """log p(x) for rows of x. Squared distances come from one matrix product per chunk of rows
    (|z|^2 + |s|^2 - 2 z.s: several times faster than differences on the CPU), and chunks of about
    ``chunk_elems`` kernel values keep rows x samples out of memory at once."""
    n, d = kde.data.shape
    h = kde.bandwidth
    norm = jnp.log(n) + 0.5 * d * jnp.log(2 * jnp.pi * h ** 2)
    z = (x - kde.mean) / kde.std
    s2 = jnp.sum(kde.data ** 2, -1)

    def rows(zb):
        d2 = jnp.sum(zb ** 2, -1)[:, None] + s2[None] - 2.0 * zb @ kde.data.T
        return jax.nn.logsumexp(-0.5 * jnp.maximum(d2, 0.0) / h ** 2, axis=-1) - norm

    m = z.shape[0]
    rows_per = max(16, min(m, chunk_elems // n))
    pad = -m % rows_per
    zp = jnp.concatenate([z, jnp.zeros((pad, d), z.dtype)]) if pad else z
    return jax.lax.map(rows, zp.reshape(-1, rows_per, d)).reshape(-1)[:m]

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


def log_density(kde: KDE, x, chunk: int = 256):
    """log p(x) for rows of x, evaluated in chunks so N x M never sits in memory at once."""
    n, d = kde.data.shape
    h = kde.bandwidth
    norm = jnp.log(n) + 0.5 * d * jnp.log(2 * jnp.pi * h ** 2)
    z = (x - kde.mean) / kde.std

    def one(zi):
        d2 = jnp.sum((kde.data - zi) ** 2, -1)
        return jax.nn.logsumexp(-0.5 * d2 / h ** 2) - norm

    return jax.lax.map(one, z, batch_size=chunk)

"""Sharding a run over the local devices of one machine (many machines: ``ucgr sweep --launcher
ray|slurm``, one cell per device; docs/cluster.md).

Environments (and everything laid out per environment: env states, commanded goals, the replay
buffer's env axis) are split over a one-axis mesh ``env``; parameters, optimiser states and the
goal pool are replicated. Each update's batch is constrained to the same axis, so every device
computes its share of the loss and XLA's partitioner averages the gradients across devices. The
program is the same one; only its inputs' placement changes, and jax.random is partitionable, so a
sharded run computes the same numbers as a one-device run up to floating-point reduction order.
"""

from __future__ import annotations

import jax
from jax.sharding import Mesh, NamedSharding, PartitionSpec as P
import numpy as np

from ucgr.errors import ConfigError

AXIS = "env"


def make_mesh(n_devices: int) -> Mesh:
    devs = jax.devices()
    if n_devices > len(devs):
        raise ConfigError(f"devices ({n_devices}) is more than the {len(devs)} available ({devs[0].platform})")
    return Mesh(np.asarray(devs[:n_devices]), (AXIS,))


def state_shardings(state, mesh: Mesh, num_envs: int, seed_axis: bool):
    """NamedShardings for a run's state, each leaf's from its shape: a leaf laid out per environment
    (an axis of ``num_envs`` first, or second after the buffer's time axis) is split on that axis,
    everything else replicated. A leaf whose other axes happen to have ``num_envs`` entries may be
    split there instead: where it is laid out changes the time a step takes, never its numbers."""
    off = 1 if seed_axis else 0

    def sharding(x):
        parts = [None] * x.ndim
        for axis in (off, off + 1):
            if axis < x.ndim and x.shape[axis] == num_envs:
                parts[axis] = AXIS
                break
        return NamedSharding(mesh, P(*parts))

    return jax.tree.map(sharding, state)


def batch_constraint(mesh: Mesh):
    """A function that pins a batch's leading (example) axis to the device axis."""
    def constrain(batch):
        return jax.tree.map(
            lambda x: jax.lax.with_sharding_constraint(x, NamedSharding(mesh, P(AXIS, *([None] * (x.ndim - 1))))),
            batch)
    return constrain


def placement(cfg):
    """(constrain_batch, place) for ``cfg.devices`` local devices: the batch constraint the Trainer is
    built with, and the function that lays a (seed-batched) state out over the devices; both the
    identity on one device."""
    n = cfg.devices or jax.device_count()
    if n == 1:
        return (lambda batch: batch), (lambda state: state)
    if cfg.n_envs % n or cfg.batch_size % n:
        raise ConfigError(f"num_envs ({cfg.n_envs}) and batch_size ({cfg.batch_size}) must be divisible by "
                          f"the {n} devices")
    mesh = make_mesh(n)
    return batch_constraint(mesh), lambda state: jax.device_put(
        state, state_shardings(state, mesh, cfg.n_envs, seed_axis=True))

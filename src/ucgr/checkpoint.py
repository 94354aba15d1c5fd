"""Checkpoints of the whole training state, written atomically; signal handling for safe stops.

A checkpoint is the full carry (parameters, optimiser states, temperature, replay buffer,
environment states, goal-strategy state, keys, counters) as one .npz of its leaves, plus where the
run stands (evaluations done, chunks done in the current interval). It is written to a temporary
file and renamed, so a SIGKILL never leaves a half-written checkpoint behind.
"""

from __future__ import annotations

import os
import signal
from pathlib import Path

import jax
import numpy as np

_PREFIX = "ckpt_"


def _name(evals: int, chunks: int) -> str:
    return f"{_PREFIX}{evals:05d}_{chunks:03d}.npz"


def all_checkpoints(ckdir: Path) -> list[Path]:
    return sorted(Path(ckdir).glob(f"{_PREFIX}*.npz")) if Path(ckdir).is_dir() else []


def latest(ckdir: Path) -> Path | None:
    found = all_checkpoints(ckdir)
    return found[-1] if found else None


def save(ckdir: Path, carry, evals: int, chunks: int, keep: int) -> Path:
    ckdir = Path(ckdir)
    ckdir.mkdir(parents=True, exist_ok=True)
    leaves = jax.device_get(jax.tree.leaves(carry))
    path = ckdir / _name(evals, chunks)
    tmp = ckdir / (path.name + ".tmp")
    with open(tmp, "wb") as f:
        np.savez(f, evals=evals, chunks=chunks, **{f"leaf_{i:05d}": np.asarray(x) for i, x in enumerate(leaves)})
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    for old in all_checkpoints(ckdir)[:-keep]:
        old.unlink()
    return path


def load_latest(ckdir: Path, like):
    """Restore the newest checkpoint into the structure of ``like`` (e.g. jax.eval_shape of init)."""
    from ucgr.config import ConfigError

    path = latest(ckdir)
    if path is None:
        raise ConfigError(f"nothing to resume: no checkpoint in {ckdir}")
    treedef = jax.tree.structure(like)
    shapes = jax.tree.leaves(like)
    with np.load(path) as z:
        names = sorted(k for k in z.files if k.startswith("leaf_"))
        if len(names) != len(shapes):
            raise ConfigError(f"checkpoint {path.name} does not fit this configuration (structure differs)")
        leaves = []
        for n, s in zip(names, shapes):
            x = z[n]
            if x.shape != tuple(s.shape):
                raise ConfigError(f"checkpoint {path.name} does not fit this configuration "
                                  f"(an array of shape {x.shape} where {tuple(s.shape)} is expected)")
            leaves.append(jax.numpy.asarray(x, dtype=s.dtype))
        evals, chunks = int(z["evals"]), int(z["chunks"])
    return jax.tree.unflatten(treedef, leaves), evals, chunks, path


class StopOnSignal:
    """While active, SIGINT and SIGTERM only set ``requested``; the loop stops at a safe point."""

    def __init__(self):
        self.requested = False
        self._old = {}

    def _handler(self, signum, frame):
        if self.requested:  # a second Ctrl-C: stop now
            raise KeyboardInterrupt
        self.requested = True

    def __enter__(self):
        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                self._old[sig] = signal.signal(sig, self._handler)
            except ValueError:  # not the main thread: leave signals alone
                pass
        return self

    def __exit__(self, *exc):
        for sig, h in self._old.items():
            signal.signal(sig, h)
        return False

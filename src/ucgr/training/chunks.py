"""The driver's arithmetic, checks and chunk loop, apart from the driver (``ucgr.training.driver``): how an
evaluation interval splits into chunks and runs through them, whether the training state fits this
machine, whether a checkpoint sits where its name says, and the training rate. Nothing here touches
a file: what a stop or a fault leaves is the run folder's."""

from __future__ import annotations

import os
import time
from dataclasses import dataclass

import jax
import numpy as np

from ucgr.errors import ConfigError, NonFiniteError, StopRequested


def seed_keys(seeds):
    """One PRNG key per seed, stacked: what the vmapped pieces take."""
    return jax.vmap(jax.random.PRNGKey)(np.asarray(seeds, np.uint32))


def chunk_bounds(rounds: int, target: int = 10) -> list[int]:
    """Round offsets that split an evaluation interval into ``min(target, rounds)`` near-equal chunks,
    from 0 to ``rounds``: the progress bar, the stop check and a mid-interval checkpoint come at each.
    The round count is traced, so chunks of unequal length run one compiled program (an interval of
    a prime number of rounds is not one long chunk)."""
    n = max(1, min(target, rounds))
    return [q * rounds // n for q in range(n + 1)]


def physical_memory() -> int | None:
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        return None


def state_bytes(carry_shape) -> int:
    """Bytes of the training state (what a checkpoint holds), from its shapes alone."""
    return sum(int(np.prod(x.shape)) * x.dtype.itemsize for x in jax.tree.leaves(carry_shape))


def check_memory(cfg, carry_shape, n_seeds: int) -> None:
    """Refuse, before compiling, a run whose training state alone cannot fit in this machine's memory
    (the replay buffer dominates it: buffer_size x (observation + goal) floats per seed)."""
    have, need = physical_memory(), state_bytes(carry_shape)
    if have and cfg.devices == 1 and need > 0.8 * have:
        per_seed = need / n_seeds / 2 ** 30
        raise ConfigError(
            f"the training state needs {need / 2 ** 30:.1f} GiB ({per_seed:.1f} GiB per seed, mostly the replay "
            f"buffer of {cfg.buffer_size} transitions) but this machine has {have / 2 ** 30:.1f} GiB; "
            f"lower --buffer-size or --num-seeds")


def check_position(carry, name: str, rounds: int, steps_per_round: int) -> None:
    """A checkpoint's environment steps match the round its name says (a release that split the
    evaluation interval into other chunks would resume from the wrong round)."""
    steps = np.asarray(jax.device_get(carry.env_steps)).ravel()
    if not np.all(steps == rounds * steps_per_round):
        raise ConfigError(f"checkpoint {name} holds {int(steps[0]):,} environment steps per seed, not the "
                          f"{rounds * steps_per_round:,} its chunk number means here (written by a release that "
                          f"split evaluation intervals differently); remove it to resume from the one before")


@dataclass
class Clock:
    """When the first update came (compilation included) and the training rate since, chunk by chunk."""
    t_start: float
    first_update: float | None = None
    train_time: float = 0.0
    trained_steps: int = 0

    def chunk(self, seconds: float, steps: int):
        if self.first_update is None:
            self.first_update = time.perf_counter() - self.t_start
        else:
            self.train_time += seconds
            self.trained_steps += steps

    @property
    def sps(self) -> float:
        return self.trained_steps / self.train_time if self.trained_steps else float("nan")


def interval(pieces, carry, evaluation: int, first_round: int, bounds, q_first: int, steps_per_round: int,
             clock, bar, stop):
    """The chunks of evaluation interval ``evaluation`` (its rounds from ``first_round``) from chunk
    ``q_first``, progress after each. A chunk that leaves a non-finite value raises NonFiniteError;
    a signal, StopRequested with the carry after the chunk (a second one: KeyboardInterrupt)."""
    for q in range(q_first, len(bounds) - 1):
        t0 = time.perf_counter()
        n_rounds = bounds[q + 1] - bounds[q]
        carry = jax.block_until_ready(pieces.chunk(carry, first_round + bounds[q], n_rounds, True))
        clock.chunk(time.perf_counter() - t0, n_rounds * steps_per_round)
        bad = [k for k, ok in jax.device_get(pieces.finite(carry)).items() if not np.all(ok)]
        if bad:
            bar.close()
            raise NonFiniteError(f"non-finite {', '.join(bad)} during evaluation interval {evaluation + 1} "
                                 f"(by env step {int(np.asarray(carry.env_steps)[0]):,})")
        bar.update(n_rounds * steps_per_round)
        if stop.at_once:   # a second signal whose KeyboardInterrupt was lost (raised in a callback)
            bar.close()
            raise KeyboardInterrupt
        if stop.requested:
            bar.close()
            raise StopRequested(carry, evaluation, q + 1)
    return carry

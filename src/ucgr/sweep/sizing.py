"""What a sweep's cells need, from shapes alone (nothing compiled or allocated): the training state a
device holds between updates (replay buffer, networks, optimiser, strategy) and the disk its
checkpoints take. ``ucgr sweep --dry-run`` prints it per cell; ``--device-memory GIB`` refuses a
cell whose state alone cannot fit, before any compilation. A program's temporaries (a batch's
activations, an evaluation's rollouts) come on top; at the ``paper`` scale the buffer dominates."""

from __future__ import annotations

from typing import NamedTuple

from ucgr.errors import ConfigError


class CellSize(NamedTuple):
    state: int        # bytes a device holds between updates, every seed
    checkpoint: int   # bytes of one checkpoint at most
    keep: int         # checkpoints kept (one more while a new one is written)

    @property
    def disk(self) -> int:
        return self.checkpoint * (self.keep + 1)


def cell_size(cfg, seeds) -> CellSize:
    # JAX, off the path of planning a sweep (``ucgr sweep`` without --dry-run sizes nothing)
    from ucgr.runs import checkpoint as ckpt
    from ucgr.training.driver import state_bytes
    from ucgr.training.restore import state_shapes

    trainer, like = state_shapes(cfg, seeds)
    filled = (trainer.cfg.prefill_rounds + trainer.total_rounds) * trainer.cfg.unroll_length
    return CellSize(state_bytes(like), ckpt.size_bound(like, filled), trainer.cfg.keep_checkpoints)


def _gib(n: int) -> str:
    from ucgr.runs.folder import gib

    return gib(n)


def size_cells(cells, device_gib: float | None = None) -> list[str]:
    """One line per cell (its state and checkpoint disk); a ConfigError naming the first cell whose
    state exceeds ``device_gib``."""
    lines = []
    for c in cells:
        size = cell_size(c.cfg, c.seeds)
        if device_gib is not None and size.state > device_gib * 2 ** 30:
            raise ConfigError(f"cell {c.name}: its training state alone needs {_gib(size.state)} (mostly the replay "
                              f"buffer of {c.cfg.buffer_size:,} transitions x {len(c.seeds)} seeds) but "
                              f"--device-memory is {device_gib:g} GiB; lower --buffer-size or --seeds")
        lines.append(f"{c.name}  seeds {c.seeds}  steps {c.cfg.steps:,}  compared on {'/'.join(c.eval_sets)}  "
                     f"state {_gib(size.state)}  checkpoints {_gib(size.disk)} ({size.keep} kept + 1)")
    return lines

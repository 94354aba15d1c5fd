"""A run's Trainer and state rebuilt from its settings: their shapes (to size a cell or restore a
checkpoint) and a finished or interrupted run opened from its folder (``ucgr render``, the
benchmark scripts and tests read runs through ``open_run``)."""

from __future__ import annotations

from pathlib import Path
from typing import Any, NamedTuple

import jax

from ucgr.errors import ConfigError
from ucgr.runs import checkpoint as ckpt
from ucgr.runs.files import read_run
from ucgr.runs.saved import saved_config
from ucgr.training.driver import seed_keys
from ucgr.training.trainer import make_train


class OpenRun(NamedTuple):
    trainer: Any      # the Trainer of the run's saved settings
    state: Any        # its newest checkpoint, every seed (leading axis)
    seeds: list
    evaluation: int   # evaluations done at that checkpoint
    checkpoint: Path


def state_shapes(cfg, seeds):
    """The cell's Trainer and its state as ShapeDtypeStructs (every seed)."""
    trainer = make_train(cfg)
    return trainer, jax.eval_shape(trainer.compiled().fresh, seed_keys(seeds))   # nothing compiled or allocated


def open_run(run_dir) -> OpenRun:
    """A finished or interrupted run from its folder: its Trainer and newest checkpoint (``ucgr
    render``, the benchmark scripts and tests read runs through this)."""
    run_dir = Path(run_dir)
    got = read_run(run_dir)
    if got is None:
        raise ConfigError(f"no config.json in {run_dir}: not a run directory")
    saved, seeds = got
    trainer, like = state_shapes(saved_config(saved), seeds)
    state, evaluation, _, path = ckpt.load_latest(run_dir / "checkpoints", like)
    return OpenRun(trainer, state, list(seeds), evaluation, path)

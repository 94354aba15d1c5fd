"""A finished or interrupted run opened from its folder for reading: its Trainer and newest checkpoint
(``ucgr render``, the benchmark scripts and tests read runs through ``open_run``)."""

from __future__ import annotations

from pathlib import Path
from typing import Any, NamedTuple

from ucgr.runs import checkpoint as ckpt
from ucgr.errors import ConfigError


class OpenRun(NamedTuple):
    trainer: Any      # the Trainer of the run's saved settings
    carry: Any        # its newest checkpoint, every seed (leading axis)
    seeds: list
    evaluation: int   # evaluations done at that checkpoint
    checkpoint: Path


def open_run(run_dir) -> OpenRun:
    """A finished or interrupted run from its folder: its Trainer and newest checkpoint (``ucgr
    render``, the benchmark scripts and tests read runs through this)."""
    from ucgr.sweep.sizing import carry_shapes
    from ucgr.runs.files import read_run, saved_config

    run_dir = Path(run_dir)
    got = read_run(run_dir)
    if got is None:
        raise ConfigError(f"no config.json in {run_dir}: not a run directory")
    saved, seeds = got
    trainer, like = carry_shapes(saved_config(saved), seeds)
    carry, evaluation, _, path = ckpt.load_latest(run_dir / "checkpoints", like)
    return OpenRun(trainer, carry, list(seeds), evaluation, path)

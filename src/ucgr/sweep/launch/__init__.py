"""Where a sweep's cells run: one launcher per file behind one interface.

A launcher has ``check(out)`` (before anything is submitted: a refusal is one ConfigError line) and
``run(todo, out, finished, status)``: it trains each ``(cell, resume)`` of ``todo`` into
``out/<cell>/`` and calls ``finished(i, cell, outcome)`` as each ends; what it says goes to its own
module's logger (``ucgr.sweep.launch.local``, ...). The sweep (``ucgr.sweep.plan``)
owns the plan, the skip/resume rules and ``sweep.json`` / ``status.json`` / ``done.json``, so every
launcher leaves the same folder behind.
"""

from __future__ import annotations

from ucgr.errors import ConfigError, closest
from ucgr.sweep.launch.local import Local
from ucgr.sweep.launch.ray_cluster import Ray
from ucgr.sweep.launch.slurm import Slurm

LAUNCHERS = ("local", "ray", "slurm")


def make(name: str, **options):
    """The launcher ``name`` with its options (those of other launchers are ignored)."""
    if name not in LAUNCHERS:
        raise ConfigError(f"unknown launcher '{name}'{closest(name, LAUNCHERS)}; one of {', '.join(LAUNCHERS)}")
    fast, progress = options.get("fast", False), options.get("progress", True)
    if name == "local":
        return Local(jobs=options.get("jobs") or 1, fast=fast, progress=progress)
    if name == "ray":
        return Ray(address=options.get("address"), cell_cpus=options.get("cell_cpus") or 1,
                   cell_gpus=options.get("cell_gpus") or 0, retries=options.get("retries", 3), fast=fast,
                   progress=progress, num_cpus=options.get("num_cpus"))
    return Slurm(partition=options.get("slurm_partition"), time_min=options.get("slurm_time") or 24 * 60,
                 cell_gpus=int(options.get("cell_gpus") or 0), cell_cpus=int(options.get("cell_cpus") or 1),
                 requeues=options.get("retries", 3), fast=fast, progress=progress,
                 cluster=options.get("slurm_cluster", "slurm"))

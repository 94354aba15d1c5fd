"""``ucgr sweep``: a grid of cells, here or on a cluster, resumed cell by cell."""

from __future__ import annotations

import click

from ucgr.errors import SweepFailed
from ucgr.runs.files import read_done
from ucgr.sweep import launch
from ucgr.sweep import plan as sw
from ucgr.sweep.sizing import size_cells


@click.command()
@click.option("--suite", type=str, default=None,
              help="one of the paper's experiments: pointmaze, antmaze-substate, antmaze-full, navix")
@click.option("--scale", type=click.Choice(["smoke", "cpu", "paper"]), default="cpu", show_default=True,
              help="budgets of a suite: smoke (a few updates per cell), cpu (hours on 2 cores), paper (GPU)")
@click.option("--env", "envs_", multiple=True, help="tasks (comma-separated or repeated; with --suite: a subset)")
@click.option("--method", "methods", multiple=True, help="methods (default: crl, ucgr, mega)")
@click.option("--goal", "goals", multiple=True, help="goal spaces (default: substate)")
@click.option("--seeds", type=click.IntRange(min=1), default=None,
              help="seeds per cell, trained together vmapped (default: the suite's, else 1)")
@click.option("--first-seed", type=click.IntRange(min=0), default=0, show_default=True,
              help="the cells' seeds are FIRST..FIRST+SEEDS-1: more seeds for a grid, pooled by `ucgr plot`")
@click.option("--set", "sets", multiple=True, metavar="KEY=V1,V2",
              help="a setting for every cell; several values make one more grid axis (repeatable)")
@click.option("--config", "config_file", type=str, default=None, help="TOML/YAML/JSON file of shared settings")
@click.option("--out", type=click.Path(file_okay=False), default=None,
              help="sweep folder (default: sweeps/<suite>-<scale>, or sweeps/custom)")
@click.option("--jobs", type=click.IntRange(min=1), default=None,
              help="cells trained at once, each in its own worker process (default: 2 at the smoke scale, else 1)")
@click.option("--fast-compile/--no-fast-compile", default=None,
              help="XLA optimisations off (default: on for the smoke scale only)")
@click.option("--plot/--no-plot", "do_plot", default=True, show_default=True,
              help="draw the figures and the table into OUT/figures at the end")
@click.option("--launcher", type=str, default="local", show_default=True,
              help="where cells run: local (this machine), ray (a Ray cluster), slurm (a SLURM job array)")
@click.option("--address", type=str, default=None,
              help="ray: the cluster's HOST:PORT, or auto (default: a local Ray started for the sweep)")
@click.option("--cell-cpus", type=click.FloatRange(min=0), default=None, help="ray, slurm: CPUs per cell (default 1)")
@click.option("--cell-gpus", type=click.FloatRange(min=0), default=None, help="ray, slurm: GPUs per cell (default 0)")
@click.option("--retries", type=click.IntRange(min=0), default=3, show_default=True,
              help="ray: retries of a cell whose worker died; slurm: requeues after preemption or time-out")
@click.option("--slurm-partition", type=str, default=None, help="slurm: the partition")
@click.option("--slurm-time", type=click.IntRange(min=1), default=None, help="slurm: minutes per job (default 1440)")
@click.option("--device-memory", type=click.FloatRange(min=0, min_open=True), default=None, metavar="GIB",
              help="refuse, before compiling, a cell whose training state alone exceeds GIB")
@click.option("--dry-run", is_flag=True, help="list the cells with the device memory and disk each needs, and exit")
@click.option("--quiet", is_flag=True, help="no progress bars")
def sweep(suite, scale, envs_, methods, goals, seeds, first_seed, sets, config_file, out, jobs, fast_compile, do_plot,
          launcher, address, cell_cpus, cell_gpus, retries, slurm_partition, slurm_time, device_memory, dry_run,
          quiet):
    """Train a grid of tasks × methods × goal spaces × settings, each cell's seeds vmapped together.

    Each cell lands in OUT/<cell>/ with the files of `ucgr train`. Started again, a sweep skips the
    cells that finished and resumes an interrupted one from its checkpoint; a failed cell is reported
    and the others go on (exit code 1 at the end). --launcher ray / slurm runs each cell on a cluster
    (OUT on a filesystem every worker shares): docs/cluster.md.
    """
    cells, fast, jobs, out = sw.plan(suite, scale, envs_, methods, goals, seeds, first_seed, sets, config_file,
                                     out, jobs, fast_compile)
    runner_of_cells = launch.make(launcher, jobs=jobs, fast=fast, progress=not quiet, address=address,
                                  cell_cpus=cell_cpus, cell_gpus=cell_gpus, retries=retries,
                                  slurm_partition=slurm_partition, slurm_time=slurm_time)
    if dry_run or device_memory:
        lines = size_cells(cells, device_memory)   # shapes only: refuses before anything compiles
        if dry_run:
            for line in lines:
                click.echo(line)
            click.echo(f"{len(cells)} cells (state: buffer, networks, optimiser; a batch's and an evaluation's "
                       f"temporaries come on top)")
            return
    failed = None
    try:
        sw.run_sweep(cells, out, fast=fast, launcher=runner_of_cells)
    except SweepFailed as e:
        failed = e
    done = [out / c.name for c in cells if read_done(out / c.name) is not None]
    if do_plot and done:
        from ucgr.report.plots import report   # matplotlib, kept off the command line's start-up

        for p in report(done, out / "figures", ["success", "maintenance", "distance"], title=suite or ""):
            click.echo(f"wrote {p}")
    if failed:
        raise failed

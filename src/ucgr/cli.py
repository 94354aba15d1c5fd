"""The ``ucgr`` command line. One flag per Config field, generated from the dataclass.

Every user error (unknown task, setting out of range, bad config file, ...) is a one-line message
on stderr and exit code 2, raised before anything is compiled. Other exit codes: 1 some cells of a
sweep failed, 3 a non-finite value, 4 a full disk mid-run (the run or sweep resumes once there is
space), 130 interrupted (docs/reliability.md).
"""

from __future__ import annotations

import json
import sys
from dataclasses import MISSING, fields
from pathlib import Path

import click

from ucgr import console
from ucgr.config import METHODS, SETTINGS, Config, from_dict, load_config_file, ratio_text, resolve, validate
from ucgr.envs import registry as tasks
from ucgr.errors import ConfigError, Fault, SweepFailed
from ucgr.report import tables, verdicts
from ucgr.report.cells import find_runs
from ucgr.runs.files import read_done
from ucgr.runs.saved import resume_settings
from ucgr.sweep import launch
from ucgr.sweep import plan as sw
from ucgr.sweep.sizing import size_cells
from ucgr.training.cache import enable_compilation_cache


def _flag_type(f):
    meta = f.metadata
    if meta["choices"]:
        return click.Choice(meta["choices"])
    t = str(f.type)
    if "bool" in t:
        return None
    if "int" in t:
        return click.INT
    if "float" in t:
        return click.FLOAT
    return click.STRING


def config_options(func):
    """Decorate a command with one option per Config field."""
    for f in reversed(fields(Config)):
        if not f.metadata.get("cli", True):
            continue
        name = f.name.replace("_", "-")
        default = f.default if f.default is not MISSING else None
        help_ = f.metadata["help"]
        if _flag_type(f) is None:
            func = click.option(f"--{name}/--no-{name}", f.name, default=default, show_default=True, help=help_)(func)
        else:
            func = click.option(f"--{name}", f.name, type=_flag_type(f), default=default,
                                show_default=default is not None, help=help_)(func)
    return func


def build_config(ctx: click.Context, kwargs: dict, config_file: str | None) -> Config:
    """File settings first, then every flag the user typed on top; then validate."""
    merged = load_config_file(config_file) if config_file else {}
    cfg = from_dict(merged)
    typed = {k: v for k, v in kwargs.items()
             if k in SETTINGS and ctx.get_parameter_source(k) == click.core.ParameterSource.COMMANDLINE}
    cfg = cfg.replace(**typed)
    return validate(cfg)


def resume_config(ctx, kwargs, config_file, run_dir, allow_change):
    """The saved configuration of ``run_dir`` with what the user typed now (flags, a config file),
    of which only the settings in ``allow_change`` may differ (``ucgr.runs.saved.resume_settings``)."""
    typed = {k for k in kwargs if ctx.get_parameter_source(k) == click.core.ParameterSource.COMMANDLINE}
    asked = build_config(ctx, kwargs, config_file).to_dict() if (config_file or typed) else None
    if config_file:
        typed |= {k.replace("-", "_") for k in load_config_file(config_file)}
    allowed = {a.strip().replace("-", "_") for a in allow_change.split(",") if a.strip()}
    return resume_settings(run_dir, asked, typed, allowed)


@click.group(context_settings={"help_option_names": ["-h", "--help"], "max_content_width": 110})
@click.pass_context
def cli(ctx):
    """ucgr: unsupervised goal-conditioned RL with contrastive critics (UCGR, CRL, MEGA)."""
    # Reuse compiled programs across runs (see ucgr.training.cache); the benchmark measures real compiles.
    if ctx.invoked_subcommand not in (None, "bench", "envs"):
        enable_compilation_cache()


@cli.command()
@click.option("--config", "config_file", type=str, default=None, help="TOML/YAML/JSON file of settings (flags override it)")
@click.option("--quiet", is_flag=True, help="no progress bar")
@click.option("--num-seeds", type=click.IntRange(min=1), default=1, show_default=True,
              help="train seeds seed, seed+1, ... together, vmapped in one compiled program")
@click.option("--resume", "resume_dir", type=str, default=None,
              help="continue the run in this directory from its last checkpoint")
@click.option("--allow-change", type=str, default="",
              help="with --resume: comma-separated settings that may differ from the saved run")
@config_options
@click.pass_context
def train(ctx, config_file, quiet, num_seeds, resume_dir, allow_change, **kwargs):
    """Train one agent and write a run directory (config, metrics, curriculum frames, parameters)."""
    from ucgr.training.driver import run   # JAX, kept off the command line's start-up

    if resume_dir:
        cfg, seeds = resume_config(ctx, kwargs, config_file, resume_dir, allow_change)
    else:
        cfg = build_config(ctx, kwargs, config_file)
        seeds = list(range(cfg.seed, cfg.seed + num_seeds))
    result = run(cfg, seeds=seeds, progress=not quiet, run_dir=resume_dir, resume=bool(resume_dir))
    last = [r for r in result.rows if r["eval"] == result.rows[-1]["eval"]]
    fmt = lambda k: " ".join(f"{r[k]:.3f}" for r in last)
    click.echo(f"done: {result.env_steps:,} steps per seed in {result.wall_time:.0f}s "
               f"(first update after {result.compile_time:.1f}s); "
               f"easy success {fmt('easy/success')}, hard success {fmt('hard/success')}")
    click.echo(f"results in {result.run_dir}")


def _int_list(text: str, what: str) -> list[int]:
    try:
        vals = [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise ConfigError(f"{what} must be a comma-separated list of integers; got '{text}'") from None
    if not vals or min(vals) < 1:
        raise ConfigError(f"{what} must be positive integers; got '{text}'")
    return vals


@cli.command()
@click.option("--config", "config_file", type=str, default=None, help="TOML/YAML/JSON file of settings")
@click.option("--methods", type=str, default=None, help="comma-separated methods to compare (default: --method)")
@click.option("--seeds", "seed_counts", type=str, default="1", show_default=True,
              help="comma-separated numbers of vmapped seeds, e.g. 1,2,4,8")
@click.option("--rounds", type=click.IntRange(min=1), default=8, show_default=True, help="training rounds per timed call")
@click.option("--reps", type=click.IntRange(min=1), default=5, show_default=True, help="timed calls (median reported)")
@click.option("--out", type=click.Path(dir_okay=False), default=None, help="write the figures as JSON here")
@click.option("--parts/--no-parts", default=True, show_default=True,
              help="also time random actions, acting, updates and evaluation alone (one compilation each)")
@config_options
@click.pass_context
def bench(ctx, config_file, methods, seed_counts, rounds, reps, out, parts, **kwargs):
    """Steps per second: acting alone, updates alone, full training, vmapped seeds; peak memory."""
    cfg = build_config(ctx, kwargs, config_file)
    counts = _int_list(seed_counts, "--seeds")
    names = [m.strip() for m in methods.split(",")] if methods else [cfg.method]
    for m in names:
        if m not in METHODS:
            raise ConfigError(f"--methods: unknown method '{m}'; choose from {', '.join(METHODS)}")
    from ucgr.training.bench import bench as run_bench   # JAX, kept off the command line's start-up

    res = run_bench(cfg, names, counts, rounds, reps, parts=parts)
    if out:
        Path(out).write_text(json.dumps(res, indent=2) + "\n")
        click.echo(f"wrote {out}")


@cli.command()
def envs():
    """List every task with its goal spaces and evaluation sets."""
    # Listed from the task registry's specs: nothing is built (an ant would load Brax, a Navix task
    # compile its layout).
    for spec in tasks.specs(listed_only=True):
        head = f"{spec.name:24s} goals: {', '.join(spec.goal_spaces):15s}"
        sets, n = spec.eval_text(), spec.default_episode_length()
        if sets is None or n is None:
            click.echo(f"{head} {spec.description}")
        else:
            click.echo(f"{head} eval: {sets}; episode {n} steps; {spec.description}")
    others = [s.name for s in tasks.specs() if not s.listed]
    if others:
        fams = sorted({s.family for s in tasks.specs() if not s.listed})
        label = "other Navix sizes" if fams == ["navix"] else "other tasks"
        click.echo(f"{label}: " + ", ".join(others))
    click.echo("Navix: a new layout every episode (--navix-layouts random), or one fixed draw (fixed, --layout-seed N)")
    click.echo("default update ratio per family (--updates-per-round; the paper: 1 update per 16 env steps):")
    for fam, spec in tasks.families().items():
        click.echo(f"  {fam:10s} {ratio_text(resolve(Config(env=spec.name), spec.discrete))}")


@cli.command()
@click.argument("run_dir", type=click.Path(file_okay=False))
@click.option("--fps", type=click.FloatRange(min=0.1), default=2.0, show_default=True)
@click.option("--out", type=click.Path(dir_okay=False), default=None, help="GIF path (default RUN_DIR/curriculum.gif)")
def curriculum(run_dir, fps, out):
    """Assemble a run's curriculum frames into one animated GIF."""
    from ucgr.runs.frames import curriculum_gif   # matplotlib, kept off the command line's start-up

    try:
        path = curriculum_gif(Path(run_dir), out, fps)
    except FileNotFoundError as e:
        raise ConfigError(str(e)) from None
    click.echo(f"wrote {path}")


@cli.command()
@click.argument("dirs", nargs=-1, required=True, type=click.Path(file_okay=False))
@click.option("--metric", "metrics", type=click.Choice(["success", "maintenance", "distance", "all"]), multiple=True,
              help="metric on the y axis (repeatable; default: success; all: the three)")
@click.option("--eval-set", type=click.Choice(["easy", "hard"]), default=None,
              help="only the panels of this evaluation set (default: both)")
@click.option("--out", type=click.Path(file_okay=False), default=None,
              help="folder for the figures and the table (default: DIR/figures for one DIR, else ./figures)")
@click.option("--title", type=str, default="", help="figure title prefix")
def plot(dirs, metrics, eval_set, out, title):
    """Figures of runs or sweeps: one panel per task, goal space and evaluation set; mean ± 1 std over seeds.

    Each DIR is a run directory (``ucgr train``) or a folder of them (``ucgr sweep``). Writes
    OUT/<metric>.png and .pdf and OUT/final.md and .csv (each cell's final metrics, mean ± std over
    seeds). A single run directory also gets its three training curves in DIR/curves.png, as before.
    """
    from ucgr.report.plots import report, training_curves   # matplotlib, kept off the command line's start-up

    for d in dirs:
        if not Path(d).is_dir():
            raise ConfigError(f"no such directory: {d}")
    runs = find_runs(dirs)
    if not runs:
        raise ConfigError(f"no run with metrics rows in {', '.join(dirs)} (looked for metrics.jsonl)")
    if len(dirs) == 1 and (Path(dirs[0]) / "metrics.jsonl").is_file():
        training_curves(runs[0].rows, Path(dirs[0]) / "curves.png", title=Path(dirs[0]).name)
        click.echo(f"wrote {Path(dirs[0]) / 'curves.png'}")
    ms = ["success", "maintenance", "distance"] if "all" in metrics else (list(dict.fromkeys(metrics)) or ["success"])
    out = Path(out) if out else (Path(dirs[0]) / "figures" if len(dirs) == 1 else Path("figures"))
    for p in report(dirs, out, ms, eval_set, title):
        click.echo(f"wrote {p}")


@cli.command()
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


@cli.command()
@click.argument("run_dir", type=click.Path(file_okay=False))
@click.option("--episodes", type=click.IntRange(min=1), default=3, show_default=True,
              help="evaluation episodes per evaluation set (easy, hard)")
@click.option("--steps", type=click.IntRange(min=0), default=0, help="steps per episode (0: the task's episode length)")
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True, help="key of the start states")
@click.option("--every", type=click.IntRange(min=1), default=2, show_default=True,
              help="HTML viewer: keep every this many steps")
def render(run_dir, episodes, steps, seed, every):
    """Roll out evaluation episodes from a run's last checkpoint: RUN_DIR/render/trajectories.png (top-down
    paths over the maze) and, for the ant, RUN_DIR/render/episodes.html (Brax's viewer)."""
    from ucgr.report.render import render as run_render   # JAX, kept off the command line's start-up

    if not Path(run_dir).is_dir():
        raise ConfigError(f"no run directory {run_dir}")
    run_render(Path(run_dir), episodes=episodes, steps=steps, seed=seed, every=every, echo=click.echo)


class _TableModes(click.Group):
    """``ucgr table``'s modes, one subcommand each. The forms the docs' markers use work too: a mode's
    flag (``--final X`` is ``final X``) and run folders alone (``DIR...`` is ``runs DIR...``)."""

    def parse_args(self, ctx, args):
        if args and args[0].startswith("--") and args[0][2:] in self.commands:
            args = [args[0][2:], *args[1:]]
        elif args and not args[0].startswith("-") and args[0] not in self.commands:
            args = ["runs", *args]
        return super().parse_args(ctx, args)


@cli.group(cls=_TableModes, invoke_without_command=True)
@click.pass_context
def table(ctx):
    """The docs' tables (Markdown) from committed run folders; each mode has its own --help."""
    if ctx.invoked_subcommand is None:
        raise click.UsageError(f"ucgr table needs a mode: {', '.join(table.commands)} (ucgr table --help)")


def _table_mode(name: str, make, what: str, doc: str):
    """A mode that prints the table ``make`` draws from its arguments (paths that must exist)."""
    @table.command(name, help=doc)
    @click.argument("paths", nargs=-1, required=True, metavar=what, type=click.Path(exists=True))
    def mode(paths):
        click.echo(make([Path(p) for p in paths]))


_table_mode("runs", tables.table, "DIR...", "A row per run folder (DIR: a run, or a sweep of them): final success, "
            "seeds at 0.5, steps to it, the frontier diagnostics; the settings that differ between rows.")
_table_mode("final", tables.final_csv_table, "CSV...", "A row per task and goal space of `ucgr plot`'s final.csv "
            "files: each method's final success on the easy / hard set.")
_table_mode("summary", verdicts.summary_table, "DIR...", "The README's table: IQM and interval per method.")
_table_mode("claims", verdicts.claims_table, "DIR...", "The paper's claims and their verdicts, with intervals.")
_table_mode("corr", verdicts.correlation_table, "DIR...", "What the curricula's scores track.")


@table.command("file")
@click.argument("path", type=click.Path(exists=True, dir_okay=False))
def table_file(path):
    """A benchmark's committed table, verbatim."""
    click.echo(Path(path).read_text().rstrip("\n"))


@table.command("update")
@click.argument("pages", nargs=-1, required=True, type=click.Path(exists=True, dir_okay=False))
def table_update(pages):
    """Regenerate every marked table (<!-- table: ... -->) of each PAGE from its data."""
    for page in pages:
        tables.update(page)


@table.command("collect")
@click.argument("sweep", type=click.Path(exists=True, file_okay=False))
@click.argument("dest", type=click.Path(file_okay=False))
def table_collect(sweep, dest):
    """Copy each finished cell's small files (metrics, config, summary, last frame) from SWEEP into DEST."""
    tables.collect(sweep, dest)


def main(argv=None):
    with console.showing():   # the library's lines and progress bars, as the command line shows them
        try:
            cli.main(args=argv, prog_name="ucgr", standalone_mode=False)
        except (ConfigError, click.UsageError, click.BadParameter) as e:
            msg = e.format_message() if isinstance(e, click.ClickException) else str(e)
            click.echo(f"ucgr: error: {' '.join(msg.split())}", err=True)
            sys.exit(2)
        except click.exceptions.Abort:
            click.echo("ucgr: interrupted", err=True)
            sys.exit(130)
        except Fault as e:   # a run or sweep stopped (non-finite, disk full, interrupted, failed cells)
            click.echo(f"ucgr: {e.prefix}{' '.join(str(e).split())}", err=True)
            sys.exit(e.exit_code)


if __name__ == "__main__":
    main()

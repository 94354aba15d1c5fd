"""``ucgr train``, ``ucgr bench`` and ``ucgr envs``: a run, its timing, and the tasks it can run on."""

from __future__ import annotations

import json
from pathlib import Path

import click

from ucgr.cli.options import build_config, config_options, int_list, resume_config
from ucgr.config.checks import validate
from ucgr.config.defaults import ratio_text, resolve
from ucgr.config.settings import METHODS, Config
from ucgr.envs import registry as tasks
from ucgr.envs.spec import NAVIX_OBS
from ucgr.errors import ConfigError


@click.command()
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


@click.command()
@click.option("--config", "config_file", type=str, default=None, help="TOML/YAML/JSON file of settings")
@click.option("--methods", type=str, default=None, help="comma-separated methods to compare (default: --method)")
@click.option("--seeds", "seed_counts", type=str, default="1", show_default=True,
              help="comma-separated numbers of vmapped seeds, e.g. 1,2,4,8")
@click.option("--rounds", type=click.IntRange(min=1), default=8, show_default=True, help="training rounds per timed call")
@click.option("--reps", type=click.IntRange(min=1), default=5, show_default=True, help="timed calls (median reported)")
@click.option("--out", type=click.Path(dir_okay=False), default=None, help="write the figures as JSON here")
@click.option("--parts/--no-parts", default=True, show_default=True,
              help="also time random actions, acting, updates and evaluation alone (one compilation each)")
@click.option("--codings", type=str, default=None,
              help="Navix: comma-separated --navix-obs values to compare, e.g. onehot,cells (one section "
                   "each, 'method:coding', timed in turn)")
@config_options
@click.pass_context
def bench(ctx, config_file, methods, seed_counts, rounds, reps, out, parts, codings, **kwargs):
    """Steps per second: acting alone, updates alone, full training, vmapped seeds; peak memory."""
    cfg = build_config(ctx, kwargs, config_file)
    counts = int_list(seed_counts, "--seeds")
    names = [m.strip() for m in methods.split(",")] if methods else [cfg.method]
    for m in names:
        if m not in METHODS:
            raise ConfigError(f"--methods: unknown method '{m}'; choose from {', '.join(METHODS)}")
    obs = [o.strip() for o in codings.split(",") if o.strip()] if codings else None
    for o in obs or ():
        if o not in NAVIX_OBS:
            raise ConfigError(f"--codings: unknown coding '{o}'; choose from {', '.join(NAVIX_OBS)}")
    if obs and ctx.get_parameter_source("navix_obs") == click.core.ParameterSource.COMMANDLINE:
        raise ConfigError("--codings sets the Navix input of each section; leave --navix-obs out")
    for o in obs or ():
        validate(cfg.replace(navix_obs=o))     # each coding refused here, before anything compiles
    from ucgr.training.bench import bench as run_bench   # JAX, kept off the command line's start-up

    res = run_bench(cfg, names, counts, rounds, reps, parts=parts, codings=obs)
    if out:
        Path(out).write_text(json.dumps(res, indent=2) + "\n")
        click.echo(f"wrote {out}")


@click.command()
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

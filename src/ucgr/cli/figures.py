"""``ucgr plot``, ``ucgr curriculum`` and ``ucgr render``: figures of runs and sweeps, a run's
curriculum as a GIF, and its evaluation episodes drawn."""

from __future__ import annotations

from pathlib import Path

import click

from ucgr.errors import ConfigError
from ucgr.report.cells import find_runs


@click.command()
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


@click.command()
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


@click.command()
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

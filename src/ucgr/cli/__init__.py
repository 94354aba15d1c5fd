"""The ``ucgr`` command line. One flag per Config field, generated from the dataclass.

Every user error (unknown task, setting out of range, bad config file, ...) is a one-line message
on stderr and exit code 2, raised before anything is compiled. Other exit codes: 1 some cells of a
sweep failed, 3 a non-finite value, 4 a full disk mid-run (the run or sweep resumes once there is
space), 130 interrupted (docs/reliability.md).
"""

from __future__ import annotations

import sys

import click

from ucgr.cli import console
from ucgr.cli.figures import curriculum, plot, render
from ucgr.cli.sweeping import sweep
from ucgr.cli.tables import table
from ucgr.cli.training import bench, envs, train
from ucgr.errors import ConfigError, Fault
from ucgr.training.cache import enable_compilation_cache


@click.group(context_settings={"help_option_names": ["-h", "--help"], "max_content_width": 110})
@click.pass_context
def cli(ctx):
    """ucgr: unsupervised goal-conditioned RL with contrastive critics (UCGR, CRL, MEGA)."""
    # Reuse compiled programs across runs (see ucgr.training.cache); the benchmark measures real compiles.
    if ctx.invoked_subcommand not in (None, "bench", "envs"):
        enable_compilation_cache()


for _command in (train, bench, envs, curriculum, plot, sweep, render, table):
    cli.add_command(_command)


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

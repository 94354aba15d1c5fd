"""``ucgr table``: the docs' tables from committed run folders, one subcommand per kind of table."""

from __future__ import annotations

from pathlib import Path

import click

from ucgr.config.settings import SETTINGS
from ucgr.report import tables, verdicts


class _TableModes(click.Group):
    """``ucgr table``'s modes, one subcommand each. The forms the docs' markers use work too: a mode's
    flag (``--final X`` is ``final X``) and run folders alone (``DIR...`` is ``runs DIR...``)."""

    def parse_args(self, ctx, args):
        if args and args[0].startswith("--") and args[0][2:] in self.commands:
            args = [args[0][2:], *args[1:]]
        elif args and not args[0].startswith("-") and args[0] not in self.commands:
            args = ["runs", *args]
        return super().parse_args(ctx, args)


@click.group(cls=_TableModes, invoke_without_command=True)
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


@table.command("summary")
@click.option("--by", default=None, metavar="SETTING[,SETTING...]",
              help="A row per value of these settings (runs may differ from the defaults in them alone), "
                   "with a ucgr > crl column: e.g. navix_goal_input, or navix_obs for runs at an earlier default.")
@click.argument("paths", nargs=-1, required=True, metavar="DIR...", type=click.Path(exists=True))
def table_summary(by, paths):
    """The README's table: IQM and interval per method."""
    names = tuple(by.split(",")) if by else None
    for name in names or ():
        if name not in SETTINGS:
            raise click.BadParameter(f"{name!r} is not a setting (ucgr train --help lists them)", param_hint="--by")
    click.echo(verdicts.summary_table([Path(p) for p in paths], by=names))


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

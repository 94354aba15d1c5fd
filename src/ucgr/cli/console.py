"""What the command line shows of the library: the ``ucgr`` loggers' lines and the progress bar.

``showing()``, held open by the command line's entry (``ucgr.cli.main``), puts one handler on the
``ucgr`` logger: each line on stdout (a warning or an error on stderr), written above the bar while
one is drawn, and a tqdm bar drawn from the driver's progress records
(``ucgr.training.driver.Progress``). The library itself draws no bar; used from Python, it only
logs.
"""

from __future__ import annotations

import contextlib
import logging
import sys

import click
from tqdm.auto import tqdm

PROGRESS = "ucgr.training.driver.progress"   # the driver's progress records (ucgr.training.driver.PROGRESS)


class Terminal(logging.Handler):
    """The ``ucgr`` loggers' lines, and the bar of the run under way (one at a time)."""

    def __init__(self):
        super().__init__(logging.DEBUG)
        self.bar = None

    def emit(self, record):
        event = getattr(record, "progress", None)
        if event is not None:
            self.progress(event)
        elif record.levelno >= logging.INFO:
            err = record.levelno >= logging.WARNING
            if self.bar is None:
                click.echo(record.getMessage(), err=err)
            else:   # above the bar, which is drawn again below it
                tqdm.write(record.getMessage(), file=sys.stderr if err else sys.stdout)

    def progress(self, event: dict):
        kind = event["event"]
        if kind == "start":
            self.close_bar()
            self.bar = tqdm(total=event["total"], initial=event["initial"], desc=event["desc"], unit="step",
                            unit_scale=True, dynamic_ncols=True)
        elif kind == "close":
            self.close_bar()
        elif self.bar is not None and kind == "advance":
            self.bar.update(event["steps"])
        elif self.bar is not None and kind == "postfix":
            self.bar.set_postfix(event["values"], refresh=True)

    def close_bar(self):
        if self.bar is not None:
            self.bar.close()
            self.bar = None


@contextlib.contextmanager
def showing():
    """The library's lines and progress bars on this terminal for the duration."""
    lib, progress, terminal = logging.getLogger("ucgr"), logging.getLogger(PROGRESS), Terminal()
    level = progress.level
    lib.addHandler(terminal)
    progress.setLevel(logging.DEBUG)   # the bar's records
    try:
        yield terminal
    finally:
        terminal.close_bar()
        lib.removeHandler(terminal)
        progress.setLevel(level)

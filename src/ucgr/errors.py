"""Every error ucgr reports to a user, each with its exit code: the ground floor every other module
may import. ``cli.main`` has one handler: a ``Fault``'s message on one line and its ``exit_code``."""

from __future__ import annotations

import difflib


class ConfigError(ValueError):
    """Bad user input: reported as one line, exit code 2."""


class Fault(RuntimeError):
    """A run or sweep that stopped for a reason the user must see: one line, ``exit_code``."""

    exit_code = 1
    prefix = "error: "


class SweepFailed(Fault):
    """Some cells failed (the others ran): exit code 1."""


class NonFiniteError(Fault):
    """A loss, gradient or parameter became NaN or infinite (exit code 3)."""

    exit_code = 3


class DiskFull(Fault):
    """A write mid-run failed for lack of space (ENOSPC, or a quota): the run stopped, keeping its last
    good checkpoint and every whole metrics row (exit code 4)."""

    exit_code = 4


class Interrupted(Fault):
    """SIGINT or SIGTERM: a checkpoint was written at the next safe point, or (before the first chunk)
    there was nothing to save (exit code 130)."""

    exit_code = 130
    prefix = ""


class StopRequested(Interrupted):
    """A signal asked the run to stop after chunk ``chunk`` of evaluation interval ``evaluation``:
    raised by the chunk loop with the ``state`` there; the run folder writes its checkpoint and
    reports an ``Interrupted`` that says how to resume. ``wall_time``: the run's seconds so far."""

    def __init__(self, state, evaluation: int, chunk: int, wall_time: float = 0.0):
        super().__init__("interrupted")
        self.state, self.evaluation, self.chunk, self.wall_time = state, evaluation, chunk, wall_time


def closest(name: str, options) -> str:
    match = difflib.get_close_matches(name, list(options), n=1, cutoff=0.5)
    return f" (did you mean '{match[0]}'?)" if match else ""


__all__ = ["ConfigError", "Fault", "SweepFailed", "NonFiniteError", "DiskFull", "Interrupted", "StopRequested", "closest"]

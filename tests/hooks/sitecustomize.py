"""Imported at start-up by every Python process of a test's ``ucgr sweep`` subprocess (the test puts
this folder first on PYTHONPATH; tests/test_sweep.py): faults placed right after a cell writes the
metrics rows of its first evaluation, in the cell's own (worker) process.

- ``UCGR_TEST_HOLD``: every cell then waits (up to 120 s) until its run has been asked to stop (the
  run's SIGTERM handler has seen a signal), after writing ``held`` in its folder: a test can signal
  the sweep while every cell is inside its run.
- ``UCGR_TEST_DIE``: the cell of that name kills its own process (SIGKILL), as an OOM kill would;
  every other cell waits for that (a file ``dying`` in the sweep folder) and a second more, so the
  death happens while it is still running.
"""

import os

_hold, _die = os.environ.get("UCGR_TEST_HOLD"), os.environ.get("UCGR_TEST_DIE")

if _hold or _die:
    import signal
    import time

    from ucgr.runs import files as _rundir

    _real = _rundir.MetricsWriter.write

    def _write(self, rows):
        _real(self, rows)
        if rows[0]["eval"] != 1:
            return
        cell = self.jsonl_path.parent
        if _die and cell.name == _die:
            (cell.parent / "dying").write_text(cell.name)
            os.kill(os.getpid(), signal.SIGKILL)
        if _die:
            deadline = time.time() + 120
            while not (cell.parent / "dying").exists() and time.time() < deadline:
                time.sleep(0.01)
            time.sleep(1.0)
        if _hold:
            (cell / "held").write_text(str(os.getpid()))
            deadline = time.time() + 120
            while time.time() < deadline:
                stop = getattr(signal.getsignal(signal.SIGTERM), "__self__", None)
                if getattr(stop, "requested", False):
                    break
                time.sleep(0.01)

    _rundir.MetricsWriter.write = _write

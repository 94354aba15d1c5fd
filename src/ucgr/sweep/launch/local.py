"""``--launcher local`` (the default): the cells one after another in this process, or ``jobs`` at
once in worker processes of this machine.

With ``jobs`` > 1 each worker is a process of its own (``spawn``), sent one cell at a time through a
pipe, and kept for the next cell. A worker that dies (an out-of-memory kill, a crash in XLA) fails
the cell it was running, with its exit code; a fresh worker takes its place and the other cells go
on. (A ``concurrent.futures`` process pool breaks as a whole when one of its processes dies, which
failed every unfinished cell.)
"""

from __future__ import annotations

import contextlib
import ctypes
import logging
import multiprocessing as mp
import os
import signal
from multiprocessing.connection import wait
from pathlib import Path

from ucgr.errors import Interrupted
from ucgr.sweep.launch.cell import train_cell
from ucgr.training.cache import enable_compilation_cache

log = logging.getLogger(__name__)


def _worker_init(fast: bool):
    os.environ.setdefault("PYTHONWARNINGS", "ignore")
    # Ctrl-C reaches every process of the terminal's group: the sweep alone takes it, and stops its
    # workers with one SIGTERM each (a second signal would make a worker stop without its checkpoint).
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:  # Linux: a worker dies with the sweep that started it
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass
    enable_compilation_cache()   # a worker is a command line of its own: the same cache (ucgr.training.cache)
    if fast:
        import jax   # kept off planning a sweep

        jax.config.update("jax_disable_most_optimizations", True)


def _worker_train(cell_dict, run_dir, resume):
    return train_cell(cell_dict, run_dir, resume, progress=False, fast=False)


def _worker_loop(conn, fast: bool):
    """A worker: cells from ``conn`` one at a time, each answered with ``(kind, value)``: ``("done",
    info)``, ``("interrupted", message)`` (it then stops) or ``("error", message)``; ``None`` ends it."""
    _worker_init(fast)
    while True:
        try:
            job = conn.recv()
        except (EOFError, OSError):
            return
        if job is None:
            return
        try:
            conn.send(("done", _worker_train(*job)))
        except Interrupted as e:
            conn.send(("interrupted", str(e)))
            return
        except BaseException as e:  # noqa: BLE001 (train_cell records the run's own failures itself)
            conn.send(("error", f"{type(e).__name__}: {e}"))


def _exit_text(code) -> str:
    if code is not None and code < 0:
        with contextlib.suppress(ValueError):
            return f"killed by {signal.Signals(-code).name}"
        return f"killed by signal {-code}"
    return f"exit code {code}"


class _Worker:
    def __init__(self, ctx, fast):
        self.conn, child = ctx.Pipe()
        self.proc = ctx.Process(target=_worker_loop, args=(child, fast))
        self.proc.start()
        child.close()
        self.cell = None


class Local:
    name = "local"

    def __init__(self, jobs: int = 1, fast: bool = False, progress: bool = True):
        self.jobs, self.fast, self.progress = jobs, fast, progress

    def check(self, out: Path) -> None:
        """Nothing to ask of this machine beyond the folder's writability, checked by the sweep."""

    def run(self, todo, out: Path, finished, status) -> None:
        if self.jobs <= 1 or len(todo) <= 1:
            self._serial(todo, out, finished, status)
        else:
            self._pool(todo, out, finished, status)

    def _serial(self, todo, out, finished, status):
        for i, (c, resume) in enumerate(todo, 1):
            log.info(f"[{i}/{len(todo)}] {'resume' if resume else 'run'} {c.name} ({len(c.seeds)} seeds)")
            status.set(c.name, state="running")
            try:
                info = train_cell(c.to_dict(), str(out / c.name), resume, progress=self.progress, fast=self.fast)
            except BaseException as e:
                status.set(c.name, state="interrupted")
                if isinstance(e, Interrupted):
                    raise Interrupted(f"sweep interrupted during cell {c.name} (checkpoint written); run the same "
                                      f"ucgr sweep command again to go on from there") from None
                raise
            finished(i, c, info)

    def _pool(self, todo, out, finished, status):
        ctx = mp.get_context("spawn")
        queue = list(todo)
        for c, _ in queue:
            status.set(c.name, state="queued")
        n = min(self.jobs, len(queue))
        workers = []
        done = set()
        try:
            workers = [_Worker(ctx, self.fast) for _ in range(n)]
            log.info(f"running in {n} worker processes")
            i = 0
            while queue or any(w.cell for w in workers):
                for k, w in enumerate(workers):
                    if w.cell is None and queue:
                        if not w.proc.is_alive():
                            workers[k] = w = _Worker(ctx, self.fast)
                        c, resume = w.cell = queue.pop(0)
                        w.conn.send((c.to_dict(), str(out / c.name), resume))
                busy = [w for w in workers if w.cell]
                wait([w.conn for w in busy] + [w.proc.sentinel for w in busy])
                for w in busy:
                    c, _ = w.cell
                    try:
                        kind, value = w.conn.recv() if w.conn.poll() else (None, None)
                    except (EOFError, OSError):
                        kind = None
                    if kind is None:
                        if w.proc.is_alive():
                            continue
                        w.proc.join()
                        # its cell failed, the others go on: a fresh worker takes the next cell
                        why = _exit_text(w.proc.exitcode)
                        value = {"state": "failed", "wall_time": 0.0,
                                 "error": f"WorkerDied: the worker process running this cell died ({why})"}
                        with contextlib.suppress(OSError):
                            (out / c.name).mkdir(parents=True, exist_ok=True)
                            (out / c.name / "error.txt").write_text(
                                f"The worker process (pid {w.proc.pid}) running this cell died ({why}) "
                                f"without an answer: killed from outside (out of memory?) or crashed.\n")
                    elif kind == "interrupted":
                        raise KeyboardInterrupt
                    elif kind == "error":   # the worker could not run the cell at all
                        value = {"state": "failed", "error": value, "wall_time": 0.0}
                    w.cell = None
                    done.add(c.name)
                    i += 1
                    finished(i, c, value)
            for w in workers:
                with contextlib.suppress(OSError):
                    w.conn.send(None)
            for w in workers:
                w.proc.join()
        except BaseException:
            procs = [w.proc for w in workers if w.proc.is_alive()]
            # the running cells write a checkpoint at their next safe point and stop (SIGTERM)
            for proc in procs:
                with contextlib.suppress(OSError):
                    proc.terminate()
            for c, _ in todo:
                if c.name not in done:
                    status.set(c.name, state="interrupted")
            log.info("stopping: the running cells stop at their next safe point and write a checkpoint there "
                     "(Ctrl-C again: at once); run the same command again to go on")
            # Wait for them: a worker dies with this process (PR_SET_PDEATHSIG), checkpoint or not.
            for proc in procs:
                proc.join()
            raise

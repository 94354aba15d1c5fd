"""``--launcher local`` (the default): the cells one after another in this process, or ``jobs`` at
once in worker processes of this machine."""

from __future__ import annotations

import contextlib
import ctypes
import logging
import multiprocessing as mp
import os
import signal
from concurrent.futures import ProcessPoolExecutor, as_completed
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
        with ProcessPoolExecutor(max_workers=self.jobs, mp_context=ctx, initializer=_worker_init,
                                 initargs=(self.fast,)) as pool:
            futs = {}
            for c, resume in todo:
                futs[pool.submit(_worker_train, c.to_dict(), str(out / c.name), resume)] = c
                status.set(c.name, state="queued")
            log.info(f"running in {self.jobs} worker processes")
            done = set()
            try:
                for i, f in enumerate(as_completed(futs), 1):
                    c = futs[f]
                    try:
                        info = f.result()
                    except Interrupted:
                        raise KeyboardInterrupt from None
                    except Exception as e:  # the worker itself died
                        info = {"state": "failed", "error": f"{type(e).__name__}: {e}", "wall_time": 0.0}
                    done.add(c.name)
                    finished(i, c, info)
            except BaseException:
                procs = list((getattr(pool, "_processes", None) or {}).values())
                pool.shutdown(wait=False, cancel_futures=True)
                # the running cells write a checkpoint at their next safe point and stop (SIGTERM)
                for proc in procs:
                    with contextlib.suppress(OSError):
                        proc.terminate()
                for c in futs.values():
                    if c.name not in done:
                        status.set(c.name, state="interrupted")
                log.info("stopping: the running cells stop at their next safe point and write a checkpoint there "
                         "(Ctrl-C again: at once); run the same command again to go on")
                # Wait for them: a worker dies with this process (PR_SET_PDEATHSIG), checkpoint or not.
                for proc in procs:
                    proc.join()
                raise

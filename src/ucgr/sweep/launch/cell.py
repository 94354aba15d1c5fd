"""One sweep cell trained where it runs (this process, a local worker, a Ray worker, a SLURM job).

A cell's folder says where it stands (``cell_state``): ``done`` once ``done.json`` exists (written
after the run's ``summary.json``, ``ucgr.runs.folder.write_done``), ``partial`` with a checkpoint to
resume from, ``stale`` when started with nothing to resume, ``new`` otherwise. ``run_cell_here``
reads that state on the worker itself, so a retried or requeued cell resumes from its last
checkpoint whoever restarts it.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import socket
import time
import traceback
from pathlib import Path

from ucgr.config.checks import from_dict
from ucgr.errors import DiskFull, Interrupted
from ucgr.runs.files import read_done
from ucgr.training.cache import enable_compilation_cache

WORKER = "worker.json"   # where the cell runs (host, process id, attempt): for people and fault tests


def cell_state(d: Path) -> str:
    """``done``, ``partial`` (has a checkpoint to resume from), ``stale`` (started, nothing to resume) or ``new``."""
    d = Path(d)
    if read_done(d) is not None:
        return "done"
    if (d / "checkpoints").is_dir() and any((d / "checkpoints").glob("ckpt_*.npz")) and (d / "config.json").is_file():
        return "partial"
    return "stale" if d.exists() else "new"


@contextlib.contextmanager
def fast_compile(on: bool):
    """XLA's optimisations off for the duration (smoke runs: compilation is their whole cost). The
    workers of a sweep with several jobs also start with the older CPU emitters
    (:func:`ucgr.training.cache.fast_compile_vars`), which a running process cannot switch to."""
    import jax   # kept off planning a sweep

    if not on:
        yield
        return
    old = bool(jax.config.read("jax_disable_most_optimizations"))
    jax.config.update("jax_disable_most_optimizations", True)
    try:
        yield
    finally:
        jax.config.update("jax_disable_most_optimizations", old)


@contextlib.contextmanager
def environ(variables: dict):
    """``os.environ`` with ``variables`` set for the duration (a child process started then inherits them)."""
    before = {k: os.environ.get(k) for k in variables}
    os.environ.update(variables)
    try:
        yield
    finally:
        for k, v in before.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def train_cell(cell_dict: dict, run_dir: str, resume: bool, progress: bool = False, fast: bool = False) -> dict:
    """Train one cell (all its seeds vmapped) and write its done marker. Returns its outcome; never raises
    for a failed run (KeyboardInterrupt and the runner's Interrupted do propagate)."""
    # JAX (the driver, the run folder's checkpoints), kept off planning a sweep
    from ucgr.runs.folder import write_done
    from ucgr.training import driver as runner

    d = Path(run_dir)
    cfg = from_dict({**cell_dict["config"], "run_dir": str(d)})
    t0 = time.perf_counter()
    try:
        with fast_compile(fast):
            res = runner.run(cfg, seeds=cell_dict["seeds"], progress=progress, run_dir=d, resume=resume)
    except (KeyboardInterrupt, Interrupted):
        raise
    except DiskFull as e:  # not the cell's fault: it resumes when the sweep is started again
        return {"state": "stopped", "reason": "disk full", "error": " ".join(str(e).split()),
                "wall_time": time.perf_counter() - t0}
    except Exception as e:  # NonFiniteError, a bug, out of memory...: recorded, the sweep goes on
        d.mkdir(parents=True, exist_ok=True)
        (d / "error.txt").write_text(traceback.format_exc())
        msg = " ".join(str(e).split()) or type(e).__name__
        return {"state": "failed", "error": f"{type(e).__name__}: {msg}", "wall_time": time.perf_counter() - t0}
    final = {k: v for k, v in res.rows[-1].items() if "/" in k} if res.rows else {}
    info = {"state": "done", "wall_time": res.wall_time, "time_to_first_update": res.compile_time,
            "env_steps": res.env_steps, "seeds": cell_dict["seeds"],
            "final_mean": {k: sum(r[k] for r in res.rows if r["eval"] == res.rows[-1]["eval"]) / len(cell_dict["seeds"])
                           for k in final}}
    (d / "error.txt").unlink(missing_ok=True)
    write_done(d, info)
    return info


def run_cell_here(cell_dict: dict, run_dir: str, fast: bool = False) -> dict:
    """A cell on a cluster worker: done already (a retry after the marker was written) is returned as
    it is, a partial one resumes from its checkpoint, a stale one starts again cleanly."""
    enable_compilation_cache()   # a worker is a command line of its own: the same cache (ucgr.training.cache)
    d = Path(run_dir)
    state = cell_state(d)
    if state == "done":
        return {**read_done(d), "state": "done"}
    if state == "stale":
        shutil.rmtree(d)
    d.mkdir(parents=True, exist_ok=True)
    attempts = json.loads((d / WORKER).read_text()).get("attempt", 0) if (d / WORKER).is_file() else 0
    (d / WORKER).write_text(json.dumps({"host": socket.gethostname(), "pid": os.getpid(), "attempt": attempts + 1,
                                        "resumed": state == "partial"}) + "\n")
    with environ({"PYTHONWARNINGS": "ignore"}):
        return train_cell(cell_dict, str(d), state == "partial", progress=False, fast=fast)

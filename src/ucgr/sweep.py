"""Grids of runs: tasks × goal spaces × methods × settings, each cell's seeds vmapped together.

``expand`` turns a grid into cells under the fairness rules; ``run_sweep`` trains the cells one
after another (or in ``jobs`` worker processes), each with ``ucgr.runner.run`` (all its seeds in one
compiled program), into ``OUT/<cell>/`` with the same files as ``ucgr train``.

A cell is finished when its ``done.json`` exists: the sweep writes it after ``run`` has returned (and
so after the run's ``summary.json``). Started again, a sweep skips finished cells and says so; a
cell that was interrupted resumes from its last checkpoint; a failed cell is recorded (its
``error.txt`` holds the traceback) and the others go on. A cell whose run stopped on a full disk is
``stopped`` (reason ``disk full``), not failed: the sweep stops there (DiskFull, exit code 4)
and resumes that cell when started again. ``OUT/sweep.json`` is the plan and ``OUT/status.json``
the state of every cell.
"""

from __future__ import annotations

import contextlib
import itertools
import json
import os
import shutil
import time
import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence

from ucgr.cache import fast_compile_vars
from ucgr import rundir, tasks
from ucgr.config import Config, EVAL_SETS, SETTINGS, from_dict, validate
from ucgr.errors import ConfigError, DiskFull, Interrupted, SweepFailed

# Settings a sweep controls itself: not allowed in --set.
_RESERVED = {"method", "env", "goal", "seed", "run_dir"}


@dataclass
class Cell:
    name: str
    cfg: Config
    seeds: list
    eval_sets: tuple            # the evaluation sets this cell is compared on

    def to_dict(self) -> dict:
        return {"name": self.name, "seeds": self.seeds, "eval_sets": list(self.eval_sets), "config": self.cfg.to_dict()}


def same_eval_sets(env: str) -> bool:
    """Whether a task's easy and hard sets are the same (Navix: one goal), from its spec."""
    return tasks.same_eval_sets(env)


def task_available(env: str) -> bool:
    return tasks.known(env)


def _fmt_value(v) -> str:
    return f"{v:g}" if isinstance(v, float) else str(v)


def cell_name(cfg: Config, grid_keys: Sequence[str] = ()) -> str:
    parts = [cfg.env, cfg.goal, cfg.method + (f"-{cfg.desired}" if cfg.method == "crl" else "")]
    parts += [f"{k}={_fmt_value(getattr(cfg, k))}" for k in grid_keys if k != "desired"]
    return "__".join(parts)


def expand(tasks: Sequence[str], methods: Sequence[str], goals: Sequence[str] = ("substate",), seeds: int = 1,
           base: dict | None = None, grid: dict | None = None, steps: dict | None = None, seed0: int = 0,
           check: bool = True) -> list[Cell]:
    """The cells of a grid.

    ``base``: settings shared by every cell; ``grid``: setting -> list of values (a cross product);
    ``steps``: task -> env steps (overrides ``base``). ``crl`` trains on the evaluation set it is
    compared on: one cell per set (``desired`` = ``easy``, ``hard``) unless ``desired`` is in the grid,
    and one cell where the task's two sets are the same; ``ucgr`` and ``mega`` never see the desired
    distribution: one cell each, compared on both sets. A single ``desired`` in ``base`` gives crl that
    one cell. With ``check``, every cell is validated
    (before anything compiles), except those of tasks this build does not have, which are an error.
    """
    base = dict(base or {})
    grid = {k.replace("-", "_"): list(v) for k, v in (grid or {}).items()}
    for k in list(base) + list(grid):
        if k not in SETTINGS:
            from ucgr.errors import closest

            raise ConfigError(f"unknown setting '{k}'{closest(k, SETTINGS)}")
        if k in _RESERVED:
            raise ConfigError(f"setting '{k}' is set by the sweep itself (use the sweep's own options)")
    if not tasks or not methods or not goals:
        raise ConfigError("a sweep needs at least one task, one method and one goal space")
    grid_desired = grid.pop("desired", None)
    keys = list(grid)
    cells, names = [], set()
    for env, goal in itertools.product(tasks, goals):
        for values in itertools.product(*(grid[k] for k in keys)):
            shared = {**base, **dict(zip(keys, values))}
            if steps and env in steps:
                shared["steps"] = steps[env]
            for method in methods:
                if method == "crl":
                    desired = grid_desired or ([base["desired"]] if "desired" in base else
                                               ["easy"] if same_eval_sets(env) else list(EVAL_SETS))
                else:
                    desired = [shared.get("desired", "easy")]
                for d in desired:
                    cfg = from_dict({**shared, "env": env, "goal": goal, "method": method, "desired": d,
                                     "seed": seed0})
                    sets = rundir.compared_sets(env, method, d)
                    name = cell_name(cfg, keys)
                    if name in names:
                        raise ConfigError(f"two cells of the sweep would be named {name}")
                    names.add(name)
                    cells.append(Cell(name, cfg, list(range(seed0, seed0 + seeds)), sets))
    if check:
        missing = sorted({c.cfg.env for c in cells if not task_available(c.cfg.env)})
        if missing:
            raise ConfigError(f"task {missing[0]} is not available in this build"
                              + (f" (nor {', '.join(missing[1:])})" if len(missing) > 1 else ""))
        for c in cells:
            try:
                validate(c.cfg)
            except ConfigError as e:
                raise ConfigError(f"cell {c.name}: {e}") from None
    return cells


def suite_cells(suite: str, scale: str, *, tasks=None, methods=None, goals=None, seeds: int | None = None,
                overrides: dict | None = None, grid: dict | None = None, check: bool = True, seed0: int = 0):
    """The cells of a named suite at a scale (optionally restricted to some of its tasks, methods, goals)."""
    from ucgr import suites

    s = suites.get(suite)
    if scale not in suites.SCALES:
        raise ConfigError(f"unknown scale '{scale}'; scales: {', '.join(suites.SCALES)}")
    sc = s.scale(scale)

    def pick(given, allowed, what):
        if not given:
            return list(allowed)
        bad = [x for x in given if x not in allowed]
        if bad:
            raise ConfigError(f"suite {suite} has no {what} '{bad[0]}'; it has: {', '.join(allowed)}")
        return list(given)

    base = {**sc.settings, **(overrides or {})}
    given = set(overrides or {}) | set(grid or {})
    st = None if "steps" in given else dict(sc.steps)
    cells = expand(pick(tasks, s.tasks, "task"), pick(methods, s.methods, "method"), pick(goals, s.goals, "goal space"),
                   seeds or sc.seeds, base, grid, st, seed0=seed0, check=check)
    return cells, sc


# ------------------------------------------------------------------------------------------------
# Running

DONE = "done.json"


def cell_state(d: Path, cell: Cell) -> str:
    """``done``, ``partial`` (has a checkpoint to resume from), ``stale`` (started, nothing to resume) or ``new``."""
    if (d / DONE).is_file():
        return "done"
    if (d / "checkpoints").is_dir() and any((d / "checkpoints").glob("ckpt_*.npz")) and (d / "config.json").is_file():
        return "partial"
    return "stale" if d.exists() else "new"


def _same(cell: Cell, d: Path) -> bool:
    return rundir.same_run(d, cell.cfg, cell.seeds)


@contextlib.contextmanager
def fast_compile(on: bool):
    """XLA's optimisations off for the duration (smoke runs: compilation is their whole cost). The
    workers of a sweep with several jobs also start with the older CPU emitters
    (:func:`ucgr.cache.fast_compile_vars`), which a running process cannot switch to."""
    import jax

    if not on:
        yield
        return
    old = bool(jax.config.read("jax_disable_most_optimizations"))
    jax.config.update("jax_disable_most_optimizations", True)
    try:
        yield
    finally:
        jax.config.update("jax_disable_most_optimizations", old)


def train_cell(cell_dict: dict, run_dir: str, resume: bool, progress: bool = False, fast: bool = False) -> dict:
    """Train one cell (all its seeds vmapped) and write its done marker. Returns its outcome; never raises
    for a failed run (KeyboardInterrupt and the runner's Interrupted do propagate)."""
    from ucgr import runner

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
    tmp = d / (DONE + ".tmp")
    tmp.write_text(json.dumps(info, indent=2) + "\n")
    os.replace(tmp, d / DONE)
    return info


@contextlib.contextmanager
def _environ(variables: dict):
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


def _worker_init(fast: bool):
    import signal

    os.environ.setdefault("PYTHONWARNINGS", "ignore")
    # Ctrl-C reaches every process of the terminal's group: the sweep alone takes it, and stops its
    # workers with one SIGTERM each (a second signal would make a worker stop without its checkpoint).
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:  # Linux: a worker dies with the sweep that started it
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass
    if fast:
        import jax

        jax.config.update("jax_disable_most_optimizations", True)


def _worker_train(cell_dict, run_dir, resume):
    return train_cell(cell_dict, run_dir, resume, progress=False, fast=False)


class Status:
    """``OUT/status.json``: every cell's state, rewritten (atomically) whenever one changes."""

    def __init__(self, out: Path, cells: list[Cell]):
        self.path = out / "status.json"
        old = {}
        if self.path.is_file():
            try:
                old = json.loads(self.path.read_text()).get("cells", {})
            except json.JSONDecodeError:
                old = {}
        self.cells = {c.name: old.get(c.name, {"state": "pending"}) for c in cells}

    def set(self, name: str, **info):
        self.cells[name] = {**{k: v for k, v in self.cells.get(name, {}).items() if k in ("runs",)}, **info}
        counts = {}
        for v in self.cells.values():
            counts[v["state"]] = counts.get(v["state"], 0) + 1
        tmp = self.path.with_suffix(".tmp")
        tmp.write_text(json.dumps({"counts": counts, "cells": self.cells}, indent=2) + "\n")
        os.replace(tmp, self.path)


def run_sweep(cells: list[Cell], out: str | os.PathLike, *, jobs: int = 1, fast: bool = False,
              progress: bool = True, echo: Callable[[str], None] = print) -> dict:
    """Train every cell not yet finished. Returns ``{cell name: outcome}``; raises SweepFailed at the end if
    any cell failed (after all the others ran)."""
    # XLA reads its flags when a process starts JAX: worker processes start with the quick-compile
    # ones, and so does this one if it has not run JAX yet (``ucgr sweep --jobs 1``).
    with _environ(fast_compile_vars() if fast else {}):
        return _run_sweep(cells, out, jobs=jobs, fast=fast, progress=progress, echo=echo)


def _run_sweep(cells, out, *, jobs, fast, progress, echo) -> dict:
    from ucgr.runfolder import writable_dir

    out = writable_dir(out, "sweep folder")
    plan = {"cells": [c.to_dict() for c in cells]}
    (out / "sweep.json").write_text(json.dumps(plan, indent=2) + "\n")
    status = Status(out, cells)
    todo, outcome = [], {}
    for c in cells:
        d = out / c.name
        state = cell_state(d, c)
        if state in ("done", "partial") and not _same(c, d):
            raise ConfigError(f"cell {c.name} in {out} was run with other settings; use another --out or remove "
                              f"{d}")
        if state == "done":
            echo(f"skip {c.name}: finished already")
            outcome[c.name] = {"state": "done", "skipped": True}
            status.set(c.name, **{**json.loads((d / DONE).read_text()), "state": "done"})
            continue
        if state == "stale":
            shutil.rmtree(d)  # started but nothing to resume from: start again cleanly
        todo.append((c, state == "partial"))
    n_skip = len(cells) - len(todo)
    echo(f"sweep: {len(cells)} cells ({n_skip} finished already, {len(todo)} to run) in {out}")
    t_start = time.perf_counter()

    def finished(i, c, info):
        outcome[c.name] = info
        status.set(c.name, **info)
        if info["state"] == "done":
            fm = info.get("final_mean", {})
            sets = " ".join(f"{s} {fm.get(f'{s}/success', float('nan')):.2f}" for s in c.eval_sets)
            echo(f"[{i}/{len(todo)}] done {c.name} in {info['wall_time']:.0f}s (success {sets})")
        elif info["state"] == "stopped":
            echo(f"[{i}/{len(todo)}] stopped: disk full {c.name}: {info['error']}")
            # The other cells would need the same disk: the sweep stops here, and resumes this cell when
            # it is started again.

            raise DiskFull(f"sweep stopped: disk full during cell {c.name} (its last good checkpoint and metrics "
                           f"rows are kept); free space, then run the same ucgr sweep command again to resume it")
        else:
            echo(f"[{i}/{len(todo)}] FAILED {c.name}: {info['error']} (traceback in {out / c.name / 'error.txt'})")

    if jobs <= 1 or len(todo) <= 1:
        for i, (c, resume) in enumerate(todo, 1):
            echo(f"[{i}/{len(todo)}] {'resume' if resume else 'run'} {c.name} ({len(c.seeds)} seeds)")
            status.set(c.name, state="running")
            try:
                info = train_cell(c.to_dict(), str(out / c.name), resume, progress=progress, fast=fast)
            except BaseException as e:
                status.set(c.name, state="interrupted")

                if isinstance(e, Interrupted):
                    raise Interrupted(f"sweep interrupted during cell {c.name} (checkpoint written); run the same "
                                      f"ucgr sweep command again to go on from there") from None
                raise
            finished(i, c, info)
    else:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor, as_completed

        ctx = mp.get_context("spawn")
        with ProcessPoolExecutor(max_workers=jobs, mp_context=ctx, initializer=_worker_init,
                                 initargs=(fast,)) as pool:
            futs = {}
            for c, resume in todo:
                futs[pool.submit(_worker_train, c.to_dict(), str(out / c.name), resume)] = c
                status.set(c.name, state="queued")
            echo(f"running in {jobs} worker processes")
            try:
                for i, f in enumerate(as_completed(futs), 1):
                    c = futs[f]
                    try:
                        info = f.result()
                    except Interrupted:
                        raise KeyboardInterrupt from None
                    except Exception as e:  # the worker itself died
                        info = {"state": "failed", "error": f"{type(e).__name__}: {e}", "wall_time": 0.0}
                    finished(i, c, info)
            except BaseException:
                procs = list((getattr(pool, "_processes", None) or {}).values())
                pool.shutdown(wait=False, cancel_futures=True)
                # the running cells write a checkpoint at their next safe point and stop (SIGTERM)
                for proc in procs:
                    with contextlib.suppress(OSError):
                        proc.terminate()
                for f, c in futs.items():
                    if c.name not in outcome:
                        status.set(c.name, state="interrupted")
                echo("stopping: the running cells stop at their next safe point and write a checkpoint there "
                     "(Ctrl-C again: at once); run the same command again to go on")
                # Wait for them: a worker dies with this process (PR_SET_PDEATHSIG), checkpoint or not.
                for proc in procs:
                    proc.join()
                raise
    wall = time.perf_counter() - t_start
    failed = [n for n, v in outcome.items() if v["state"] == "failed"]
    done = len(outcome) - len(failed)
    echo(f"sweep: {done} of {len(cells)} cells finished ({n_skip} skipped as finished already), "
         f"{len(failed)} failed, in {wall:.0f}s")
    (out / "sweep_summary.json").write_text(json.dumps({"wall_time": wall, "cells": len(cells), "skipped": n_skip,
                                                  "failed": failed}, indent=2) + "\n")
    if failed:
        raise SweepFailed(f"{len(failed)} of {len(cells)} cells failed: {', '.join(failed)}; see {out / 'status.json'}")
    return outcome

"""Grids of runs: tasks × goal spaces × methods × settings, each cell's seeds vmapped together.

``expand`` turns a grid into cells under the fairness rules; ``run_sweep`` trains the cells with a
launcher (``ucgr.sweep.launch``: here one after another or in ``jobs`` worker processes, a Ray cluster, a
SLURM job array), each with ``ucgr.training.driver.run`` (all its seeds in one compiled program), into
``OUT/<cell>/`` with the same files as ``ucgr train``.

A cell is finished when its ``done.json`` exists: the sweep writes it after ``run`` has returned (and
so after the run's ``summary.json``). Started again, a sweep skips finished cells and says so; a
cell that was interrupted resumes from its last checkpoint; a failed cell is recorded (its
``error.txt`` holds the traceback) and the others go on. A cell whose run stopped on a full disk is
``stopped`` (reason ``disk full``), not failed: the sweep stops there (DiskFull, exit code 4)
and resumes that cell when started again. ``OUT/sweep.json`` is the plan and ``OUT/status.json``
the state of every cell. What a sweep says goes to the ``ucgr.sweep`` loggers.
"""

from __future__ import annotations

import contextlib
import itertools
import json
import logging
import os
import shutil
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence

from ucgr.training.cache import fast_compile_vars
from ucgr.sweep import launch, suites
from ucgr.sweep.launch.cell import cell_state, environ
from ucgr.runs import files as rundir
from ucgr.runs import loggers
from ucgr.runs import saved as saved_run
from ucgr.runs.files import DONE  # noqa: F401  (sw.DONE: a finished cell's marker, for callers)
from ucgr.envs import registry as tasks
from ucgr.config.checks import from_dict, load_config_file, validate
from ucgr.config.settings import Config, EVAL_SETS, SETTINGS
from ucgr.errors import ConfigError, DiskFull, SweepFailed, closest

log = logging.getLogger(__name__)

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
                    sets = saved_run.compared_sets(env, method, d)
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

def _same(cell: Cell, d: Path) -> bool:
    return saved_run.same_run(d, cell.cfg, cell.seeds)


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


class _Echo(logging.Handler):
    """Each line handed to a caller's own function."""

    def __init__(self, echo: Callable[[str], None]):
        super().__init__()
        self.echo = echo

    def emit(self, record):
        self.echo(record.getMessage())


@contextlib.contextmanager
def _lines_to(echo: Callable[[str], None] | None):
    """The ``ucgr.sweep`` loggers' lines handed to ``echo`` alone for the duration (where given)."""
    if echo is None:
        yield
        return
    sweep_log, handler = logging.getLogger("ucgr.sweep"), _Echo(echo)
    propagate, sweep_log.propagate = sweep_log.propagate, False
    sweep_log.addHandler(handler)
    try:
        yield
    finally:
        sweep_log.removeHandler(handler)
        sweep_log.propagate = propagate


def run_sweep(cells: list[Cell], out: str | os.PathLike, *, jobs: int = 1, fast: bool = False,
              progress: bool = True, echo: Callable[[str], None] | None = None, launcher=None) -> dict:
    """Train every cell not yet finished, with ``launcher`` (``ucgr.sweep.launch``; default: local, ``jobs``
    at once). Returns ``{cell name: outcome}``; raises SweepFailed at the end if any cell failed (after
    all the others ran). Its lines go to the ``ucgr.sweep`` loggers, or to ``echo`` alone where given."""
    launcher = launcher or launch.make("local", jobs=jobs, fast=fast, progress=progress)
    # XLA reads its flags when a process starts JAX: worker processes start with the quick-compile
    # ones, and so does this one if it has not run JAX yet (``ucgr sweep --jobs 1``).
    with environ(fast_compile_vars() if fast else {}), _lines_to(echo):
        try:
            return _run_sweep(cells, out, launcher)
        finally:
            getattr(launcher, "close", lambda: None)()


def _run_sweep(cells, out, launcher) -> dict:
    # JAX (the run folder's checkpoints), kept off planning a sweep
    from ucgr.runs.folder import writable_dir

    for kind in sorted({c.cfg.log for c in cells}):   # a missing package: one line, before the folder is made
        loggers.check(kind)
    out = writable_dir(out, "sweep folder")
    launcher.check(out)   # before anything is written or submitted
    plan = {"cells": [c.to_dict() for c in cells]}
    (out / "sweep.json").write_text(json.dumps(plan, indent=2) + "\n")
    status = Status(out, cells)
    todo, outcome = [], {}
    for c in cells:
        d = out / c.name
        state = cell_state(d)
        if state in ("done", "partial") and not _same(c, d):
            raise ConfigError(f"cell {c.name} in {out} was run with other settings; use another --out or remove "
                              f"{d}")
        if state == "done":
            log.info(f"skip {c.name}: finished already")
            outcome[c.name] = {"state": "done", "skipped": True}
            status.set(c.name, **{**rundir.read_done(d), "state": "done"})
            continue
        if state == "stale":
            shutil.rmtree(d)  # started but nothing to resume from: start again cleanly
        todo.append((c, state == "partial"))
    n_skip = len(cells) - len(todo)
    log.info(f"sweep: {len(cells)} cells ({n_skip} finished already, {len(todo)} to run) in {out}")
    t_start = time.perf_counter()

    def finished(i, c, info):
        outcome[c.name] = info
        status.set(c.name, **info)
        if info["state"] == "done":
            fm = info.get("final_mean", {})
            sets = " ".join(f"{s} {fm.get(f'{s}/success', float('nan')):.2f}" for s in c.eval_sets)
            log.info(f"[{i}/{len(todo)}] done {c.name} in {info['wall_time']:.0f}s (success {sets})")
        elif info["state"] == "stopped":
            log.info(f"[{i}/{len(todo)}] stopped: disk full {c.name}: {info['error']}")
            # The other cells would need the same disk: the sweep stops here, and resumes this cell when
            # it is started again.
            raise DiskFull(f"sweep stopped: disk full during cell {c.name} (its last good checkpoint and metrics "
                           f"rows are kept); free space, then run the same ucgr sweep command again to resume it")
        else:
            log.info(f"[{i}/{len(todo)}] FAILED {c.name}: {info['error']} (traceback in {out / c.name / 'error.txt'})")

    launcher.run(todo, out, finished, status)
    wall = time.perf_counter() - t_start
    failed = [n for n, v in outcome.items() if v["state"] == "failed"]
    done = len(outcome) - len(failed)
    log.info(f"sweep: {done} of {len(cells)} cells finished ({n_skip} skipped as finished already), "
             f"{len(failed)} failed, in {wall:.0f}s")
    (out / "sweep_summary.json").write_text(json.dumps({"wall_time": wall, "cells": len(cells), "skipped": n_skip,
                                                  "failed": failed}, indent=2) + "\n")
    if failed:
        raise SweepFailed(f"{len(failed)} of {len(cells)} cells failed: {', '.join(failed)}; see {out / 'status.json'}")
    return outcome


# ------------------------------------------------------------------------------------------------
# The command line's grid

def _parse_set(items) -> dict:
    grid = {}
    for it in items:
        key, eq, vals = it.partition("=")
        key = key.strip().replace("-", "_")
        if not eq or not key or not vals.strip():
            raise ConfigError(f"--set takes KEY=V1,V2,...; got '{it}'")
        if key not in SETTINGS:
            raise ConfigError(f"--set: unknown setting '{key}'{closest(key, SETTINGS)}")
        grid[key] = [v.strip() for v in vals.split(",") if v.strip()]
    return grid


def _split(values) -> list[str]:
    return [x.strip() for v in values for x in v.split(",") if x.strip()]


def plan(suite, scale, envs_, methods, goals, seeds, first_seed, sets, config_file, out, jobs, fast_compile):
    """``ucgr sweep``'s arguments as (cells, fast compile, jobs, OUT): a suite's grid, or one of
    ``--env/--method/--goal/--set`` (a ``--set`` of several values is one more grid axis)."""
    grid = _parse_set(sets)
    single = {k: v[0] for k, v in grid.items() if len(v) == 1}
    grid = {k: v for k, v in grid.items() if len(v) > 1}
    file_settings = load_config_file(config_file) if config_file else {}
    for k in file_settings:
        if k.replace("-", "_") in _RESERVED:
            raise ConfigError(f"config file: '{k}' is set by the sweep itself")
    overrides = {**{k.replace("-", "_"): v for k, v in file_settings.items()}, **single}
    envs_, methods, goals = _split(envs_), _split(methods), _split(goals)
    if suite:
        cells, sc = suite_cells(suite, scale, tasks=envs_, methods=methods, goals=goals, seeds=seeds,
                                overrides=overrides, grid=grid, seed0=first_seed)
        return (cells, sc.fast_compile if fast_compile is None else fast_compile, jobs or sc.jobs,
                Path(out or f"sweeps/{suite}-{scale}"))
    if not envs_:
        raise ConfigError("ucgr sweep needs --suite NAME or --env TASK[,TASK...]")
    cells = expand(envs_, methods or ["crl", "ucgr", "mega"], goals or ["substate"], seeds or 1, overrides, grid,
                   seed0=first_seed)
    return cells, bool(fast_compile), jobs or 1, Path(out or "sweeps/custom")

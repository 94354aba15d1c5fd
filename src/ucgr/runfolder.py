"""One run's folder, opened once: it owns every file the run writes and what a full disk means.

``RunFolder(path, resume)`` checks the folder is writable and, for a new run, that it holds no
earlier run; then the driver only says what happened (``write_config``, ``resume_from``, ``record``,
``frame``, ``checkpoint``, ``finish``). Each write that fails for lack of space (ENOSPC, a quota)
becomes one ``DiskFull`` line naming what was being written, what the folder kept and how to go on.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import errno as _errno
import json
import os
import shutil
from pathlib import Path
from typing import Any, NamedTuple

import jax
import numpy as np

from ucgr import checkpoint as ckpt
from ucgr.errors import ConfigError, DiskFull
from ucgr.rundir import MetricsWriter, write_config

_NO_SPACE = (_errno.ENOSPC, _errno.EDQUOT)


def gib(n: int) -> str:
    return f"{n / 2 ** 30:.2f} GiB" if n >= 2 ** 27 else f"{n / 2 ** 20:.1f} MiB"


def human(n: int) -> str:
    return f"{n / 2 ** 10:.1f} KiB" if n < 2 ** 20 else gib(n)


def writable_dir(path, what: str) -> Path:
    """``path`` created if need be and checked writable, or a one-line ConfigError (before compiling)."""
    out = Path(path)
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".ucgr-write-test"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as e:
        raise ConfigError(f"cannot write the {what} {out}: {e.strerror or e}") from None
    return out


def _free(folder: Path) -> int | None:
    try:
        return shutil.disk_usage(folder).free
    except OSError:
        return None


def _params(learner_state) -> dict:
    """What params.msgpack holds: every seed's networks and temperature."""
    return {"critic": learner_state.critic, "actor": learner_state.actor, "log_alpha": learner_state.log_alpha}


def save_params(path: Path, learner_state):
    from flax import serialization

    tmp = path.with_suffix(".tmp")
    try:
        tmp.write_bytes(serialization.to_bytes(jax.device_get(_params(learner_state))))
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def load_params(path: Path, learner_state):
    """``learner_state`` (shaped like the run's, e.g. a fresh one) with params.msgpack's networks and
    temperature in place of its own."""
    from flax import serialization

    got = serialization.from_bytes(_params(learner_state), Path(path).read_bytes())
    return learner_state._replace(**got)


class RunFolder:
    """The folder of one run: config.json, metrics rows, checkpoints/, resumes.jsonl, curriculum
    frames, params.msgpack and summary.json."""

    def __init__(self, path, resume: bool = False):
        self.path = writable_dir(path, "run directory")
        self.ckdir = self.path / "checkpoints"
        self.writer = MetricsWriter(self.path)
        if not resume and (self.writer.jsonl_path.exists() or ckpt.latest(self.ckdir)):
            # A new run here would mix its rows with the earlier run's, and --resume could pick up the
            # earlier run's checkpoint.
            raise ConfigError(f"the run directory {self.path} holds an earlier run (metrics rows or checkpoints); "
                              f"continue it with ucgr train --resume {self.path}, or choose another --run-dir")

    # ------------------------------------------------------------------ a full disk
    def _done_evals(self) -> int:
        return len({r["eval"] for r in self.writer.read()})

    def disk_full(self, what: str, folder: Path, need: int | None) -> DiskFull:
        """The one-line DiskFull of a failed write of ``what`` (``need`` bytes, if known) into ``folder``."""
        free = _free(folder)
        needs = f"needs {need:,} bytes ({human(need)})" if need is not None else "needs more space"
        has = f", {free:,} bytes free" if free is not None else ""
        last, rows, out = ckpt.latest(self.ckdir), self._done_evals(), self.path
        kept = (f"kept the last good checkpoint {last.name} and {rows} evaluation(s) of metrics rows; free space, "
                f"then resume with: ucgr train --resume {out}") if last else (
                f"kept {rows} evaluation(s) of metrics rows, no checkpoint was written yet; free space, then start "
                f"the run again after removing {out}")
        return DiskFull(f"disk full: writing {what} {needs} in {folder}{has}; {kept}")

    @contextlib.contextmanager
    def guard(self, what: str, folder: Path | None = None, need: int | None = None):
        """A write of ``what`` into ``folder`` (default: the run folder) whose ENOSPC/EDQUOT is a DiskFull."""
        try:
            yield
        except OSError as e:
            if e.errno not in _NO_SPACE:
                raise
            folder = folder or self.path
            if isinstance(e, ckpt.WriteError):
                folder, need = e.folder, e.need
            raise self.disk_full(what, folder, need) from None

    # ------------------------------------------------------------------ the files
    def check_disk(self, keep: int, need_one: int) -> str:
        """Refuse, before compiling, checkpoints that cannot fit on this folder's disk: ``keep`` kept
        plus the one being written (``need_one``: a checkpoint's size at most). Returns the run's line."""
        free = shutil.disk_usage(self.path).free
        need = need_one * (keep + 1)
        line = (f"checkpoints: up to {gib(need_one)} each, {keep} kept ({gib(need)} with the one "
                f"being written); {gib(free)} free in {self.path}")
        if free < need:
            raise ConfigError(f"not enough disk for the checkpoints: {line}; lower --keep-checkpoints or "
                              f"--buffer-size, or choose another --run-dir")
        return line

    def write_config(self, cfg, seeds, resolved: dict):
        with self.guard("config.json"):
            write_config(self.path, cfg, seeds, resolved)

    def resume_from(self, like, changed: dict | None):
        """The last checkpoint (carry, evaluation, chunk, file), the metrics rows cut back to it, and a
        line in resumes.jsonl saying what the run goes on from (and which settings changed)."""
        carry, e0, q0, found = ckpt.load_latest(self.ckdir, like)
        ckpt.remove_partial(self.ckdir)
        with self.guard("the metrics files"):
            rows = self.writer.truncate(e0)
            with open(self.path / "resumes.jsonl", "a") as f:
                f.write(json.dumps({"checkpoint": found.name, "eval": e0, "chunk": q0, "changed": changed or {},
                                    "time": _dt.datetime.now().isoformat(timespec="seconds")}) + "\n")
        return carry, e0, q0, found, rows

    def record(self, rows: list[dict], evaluation: int):
        """One whole row per seed of an evaluation, in both metrics files (flushed and fsynced)."""
        need = sum(len(t.encode()) for _, t in self.writer.texts(rows))
        with self.guard(f"the metrics rows of evaluation {evaluation}", need=need):
            self.writer.write(rows)

    def frame(self, trainer, index: int, picture) -> Path | None:
        """The curriculum frame of evaluation ``index`` (None for a task without a layout)."""
        if trainer.task.layout is None:
            return None
        from ucgr.frames import curriculum_frame

        frames = self.path / "curriculum"
        with self.guard(f"the curriculum frame of evaluation {index}", frames):
            frames.mkdir(exist_ok=True)
            path = frames / f"eval_{index:03d}.png"
            curriculum_frame(trainer, picture, path, index)
        return path

    def checkpoint(self, carry, evaluation: int, chunk: int, keep: int, what: str | None = None) -> Path:
        with self.guard(what or f"checkpoint {ckpt._name(evaluation, chunk)}", self.ckdir):
            return ckpt.save(self.ckdir, carry, evaluation, chunk, keep)

    def latest_checkpoint(self):
        return ckpt.latest(self.ckdir)

    def finish(self, learner_state, summary: dict):
        """params.msgpack (every seed's networks) and summary.json: the run is complete."""
        with self.guard("params.msgpack"):
            save_params(self.path / "params.msgpack", learner_state)
        with self.guard("summary.json"):
            (self.path / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")


class OpenRun(NamedTuple):
    trainer: Any      # the Trainer of the run's saved settings
    carry: Any        # its newest checkpoint, every seed (leading axis)
    seeds: list
    evaluation: int   # evaluations done at that checkpoint
    checkpoint: Path


def open_run(run_dir) -> OpenRun:
    """A finished or interrupted run from its folder: its Trainer and newest checkpoint (``ucgr
    render``, the benchmark scripts and tests read runs through this)."""
    from ucgr.loop import make_train
    from ucgr.rundir import read_run, saved_config

    run_dir = Path(run_dir)
    got = read_run(run_dir)
    if got is None:
        raise ConfigError(f"no config.json in {run_dir}: not a run directory")
    saved, seeds = got
    trainer = make_train(saved_config(saved))
    keys = jax.vmap(jax.random.PRNGKey)(np.asarray(seeds, np.uint32))
    like = jax.eval_shape(trainer.compiled().fresh, keys)   # shapes only: nothing is compiled or allocated
    carry, evaluation, _, path = ckpt.load_latest(run_dir / "checkpoints", like)
    return OpenRun(trainer, carry, list(seeds), evaluation, path)

"""One run's folder, opened once: it owns every file the run writes and what a stop or a fault leaves.

``RunFolder(path, resume, keep)`` checks the folder is writable and, for a new run, that it holds no
earlier run. Held open for the run (``with folder:``), the driver only says what happened
(``start``, ``evaluated``); a run that stops leaves through it: a signal's checkpoint is written
there, a non-finite value's message names the last good checkpoint, and a write that fails for lack
of space (ENOSPC, a quota) becomes one ``DiskFull`` line naming what was being written (each write
says what it is before it starts), what the folder kept and how to go on. A sweep cell's folder
also gets ``done.json``, its outcome, once its run has returned (``write_done``; read back with
``ucgr.runs.files.read_done``).
"""

from __future__ import annotations

import datetime as _dt
import errno as _errno
import json
import os
import shutil
from pathlib import Path
from typing import Any, NamedTuple

from ucgr.runs import checkpoint as ckpt
from ucgr.errors import ConfigError, DiskFull, Interrupted, NonFiniteError, StopRequested
from ucgr.runs.files import DONE, MetricsWriter
from ucgr.runs.saved import save_config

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


def write_done(run_dir, info: dict) -> None:
    """A sweep cell's ``done.json``: its outcome, written whole (a temporary file, then renamed) once
    its run has returned, so after the run's summary.json."""
    tmp = Path(run_dir) / (DONE + ".tmp")
    tmp.write_text(json.dumps(info, indent=2) + "\n")
    os.replace(tmp, Path(run_dir) / DONE)


class Start(NamedTuple):
    """What a run starts from: config.json's resolved settings, and on a resume the checkpoint's
    state, position and file and the metrics rows kept up to it."""
    resolved: dict
    rows: list
    state: Any = None
    evaluation: int = 0
    chunk: int = 0
    checkpoint: Path | None = None
    wall_time: float = 0.0   # the run's seconds before this start (its earlier starts')


class Write(NamedTuple):
    """The write under way: what a full disk during it is reported as."""
    what: str
    folder: Path | None = None   # default: the run folder
    need: int | None = None      # bytes, where known


class RunFolder:
    """The folder of one run: config.json, metrics rows, checkpoints/, resumes.jsonl, curriculum
    frames, params.msgpack and summary.json; held open (``with folder:``) for the run."""

    def __init__(self, path, resume: bool = False, keep: int = 1):
        """Refused here, before anything is built: a folder that cannot be written, and a new run's
        folder that holds an earlier run. ``keep``: checkpoints kept."""
        self.path = writable_dir(path, "run directory")
        self.ckdir = self.path / "checkpoints"
        self.writer = MetricsWriter(self.path)
        self.writing: Write | None = None   # set by each write before it starts, cleared after it
        self.cut_to: int | None = None      # on a resume: the evaluation the metrics files go back to
        self.keep, self.resume = keep, resume
        if not resume and (self.writer.jsonl_path.exists() or ckpt.latest(self.ckdir)):
            # A new run here would mix its rows with the earlier run's, and --resume could pick up the
            # earlier run's checkpoint.
            raise ConfigError(f"the run directory {self.path} holds an earlier run (metrics rows or checkpoints); "
                              f"continue it with ucgr train --resume {self.path}, or choose another --run-dir")

    # ------------------------------------------------------------------ how a run leaves
    def __enter__(self):
        return self

    def __exit__(self, kind, e, tb):
        """A run that stops while its folder is open leaves by one of these, each saying what the
        folder kept: a full disk (``DiskFull``), a non-finite value (its last good checkpoint), a
        signal (the checkpoint written here, where the chunk loop stopped)."""
        if isinstance(e, StopRequested):
            self.writing = Write("the checkpoint at the stop", self.ckdir)
            try:
                path = ckpt.save(self.ckdir, e.state, e.evaluation, e.chunk, self.keep, e.wall_time)
            except OSError as err:
                self._no_space(err)
                raise
            raise Interrupted(f"interrupted; checkpoint {path.name} written. Resume with: "
                              f"ucgr train --resume {self.path}") from None
        if isinstance(e, NonFiniteError):
            last = ckpt.latest(self.ckdir)
            raise NonFiniteError(f"{e}; " + (f"last good checkpoint kept: {last}" if last else
                                             "no checkpoint was written yet")) from None
        if isinstance(e, OSError):
            self._no_space(e)
        return False

    def _no_space(self, e: OSError):
        """``e`` as DiskFull where it is a full disk during a declared write."""
        if e.errno in _NO_SPACE and self.writing is not None:
            w = self.writing
            folder, need = (e.folder, e.need) if isinstance(e, ckpt.WriteError) else (w.folder or self.path, w.need)
            raise self.disk_full(w.what, folder, need) from None

    def disk_full(self, what: str, folder: Path, need: int | None) -> DiskFull:
        """The one-line DiskFull of a failed write of ``what`` (``need`` bytes, if known) into ``folder``."""
        free = _free(folder)
        needs = f"needs {need:,} bytes ({human(need)})" if need is not None else "needs more space"
        has = f", {free:,} bytes free" if free is not None else ""
        rows, last, out = len({r["eval"] for r in self.writer.read()}), ckpt.latest(self.ckdir), self.path
        kept = (f"kept the last good checkpoint {last.name} and {rows} evaluation(s) of metrics rows; free space, "
                f"then resume with: ucgr train --resume {out}") if last else (
                f"kept {rows} evaluation(s) of metrics rows, no checkpoint was written yet; free space, then start "
                f"the run again after removing {out}")
        return DiskFull(f"disk full: writing {what} {needs} in {folder}{has}; {kept}")

    # ------------------------------------------------------------------ the files
    def start(self, cfg, seeds, resolved_cfg, like, need_one: int) -> Start:
        """Before compiling: the checkpoints' disk checked (``keep`` kept plus the one being written,
        ``need_one`` bytes each at most; ``disk_line`` says so), config.json written (a new run, or a
        resume whose settings changed: it then says what the run goes on with, resumes.jsonl what
        changed), and on a resume the last checkpoint loaded (``like``: the state's shapes) and the
        metrics rows cut back to it."""
        free, keep, resume = shutil.disk_usage(self.path).free, self.keep, self.resume
        need = need_one * (keep + 1)
        self.disk_line = (f"checkpoints: up to {gib(need_one)} each, {keep} kept ({gib(need)} with the one "
                          f"being written); {gib(free)} free in {self.path}")
        if free < need:
            raise ConfigError(f"not enough disk for the checkpoints: {self.disk_line}; lower --keep-checkpoints or "
                              f"--buffer-size, or choose another --run-dir")
        rows = self.writer.read() if resume else []
        self.writing = Write("config.json")
        resolved, changed = save_config(self.path, cfg, seeds, resolved_cfg, resume)
        self.writing = None
        if not resume:
            return Start(resolved, [])
        state, e0, q0, found = ckpt.load_latest(self.ckdir, like)
        ckpt.remove_partial(self.ckdir)
        # Rows after the checkpoint are redone: the files are cut back to it before the next row is
        # written (an interruption before then leaves them as they were).
        self.cut_to = e0
        self.writing = Write("resumes.jsonl")
        with open(self.path / "resumes.jsonl", "a") as f:   # what the run goes on from, and what changed
            f.write(json.dumps({"checkpoint": found.name, "eval": e0, "chunk": q0, "changed": changed or {},
                                "time": _dt.datetime.now().isoformat(timespec="seconds")}) + "\n")
        self.writing = None
        kept = [r for r in rows if r["eval"] <= e0]
        # A checkpoint written before it kept the wall time: the last kept row's (a lower bound).
        before = ckpt.saved_wall_time(found)
        before = before if before is not None else (kept[-1]["wall_time"] if kept else 0.0)
        return Start(resolved, kept, state, e0, q0, found, before)

    def evaluated(self, rows: list[dict], evaluation: int, trainer, picture, state, final: dict | None = None
                  ) -> Path | None:
        """An evaluation's files: one whole row per seed in both metrics files (flushed and fsynced);
        after the last one (``final``: summary.json's contents) params.msgpack and summary.json, the
        mark of a complete run; where ``state`` is given a checkpoint; then the curriculum frame
        (returned; None for a task without a layout). The rows come first, so a checkpoint never runs
        ahead of them; summary.json comes before the last checkpoint, so a run stopped between the
        last rows and summary.json resumes from the checkpoint before and redoes the last interval."""
        if self.cut_to is not None:
            self.writing = Write("the metrics files")
            self.writer.truncate(self.cut_to)
            self.cut_to = None
        self.writing = Write(f"the metrics rows of evaluation {evaluation}",
                             need=sum(len(t.encode()) for _, t in self.writer.texts(rows)))
        self.writer.write(rows)
        if final is not None:
            self.writing = Write("params.msgpack")
            ckpt.save_params(self.path / "params.msgpack", state.carry.learner)
            self.writing = Write("summary.json")
            (self.path / "summary.json").write_text(json.dumps(final, indent=2) + "\n")
        if state is not None:
            self.writing = Write(f"checkpoint {ckpt.checkpoint_name(evaluation, 0)}", self.ckdir)
            ckpt.save(self.ckdir, state, evaluation, 0, self.keep, rows[0]["wall_time"])
        frame = None
        if trainer.task.layout is not None:
            # matplotlib, imported by a run that draws frames only (kept off the CLI's start-up and sweep planning)
            from ucgr.runs.frames import curriculum_frame

            frames = self.path / "curriculum"
            self.writing = Write(f"the curriculum frame of evaluation {evaluation}", frames)
            frames.mkdir(exist_ok=True)
            frame = frames / f"eval_{evaluation:03d}.png"
            curriculum_frame(trainer, picture, frame, evaluation)
        self.writing = None
        return frame

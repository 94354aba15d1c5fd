"""One run's folder, opened once: it owns every file the run writes and what a full disk means.

``RunFolder(path, resume)`` checks the folder is writable and, for a new run, that it holds no
earlier run; then the driver only says what happened (``start``, ``evaluated``, ``checkpoint``,
``finish``). Each write that fails for lack of space (ENOSPC, a quota)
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

from ucgr import checkpoint as ckpt
from ucgr.errors import ConfigError, DiskFull
from ucgr.config import resolved_summary
from ucgr.rundir import METRICS_CSV, METRICS_JSONL, changed_settings, read_metrics, write_config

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


def _fmt(v) -> str:
    return f"{v:.6g}" if isinstance(v, float) else str(v)


class MetricsWriter:
    """Appends rows to metrics.csv and metrics.jsonl; each row is written whole and synced."""

    def __init__(self, run_dir: Path):
        run_dir = Path(run_dir)
        self.run_dir = run_dir
        self.csv_path = run_dir / METRICS_CSV
        self.jsonl_path = run_dir / METRICS_JSONL
        self.columns = None

    def read(self) -> list[dict]:
        return read_metrics(self.run_dir)

    def truncate(self, evals: int) -> list[dict]:
        """Keep only rows of evaluations <= evals (those after a checkpoint are redone on resume)."""
        rows = [r for r in self.read() if r["eval"] <= evals]
        self.columns = list(rows[0].keys()) if rows else None
        # Written beside and renamed over: a failed write (a full disk) leaves the old files as they were.
        tmps = [(path, path.with_name(path.name + ".tmp")) for path in (self.csv_path, self.jsonl_path)]
        try:
            if rows:
                for (_, tmp), (_, text) in zip(tmps, self._texts(rows, header=True)):
                    with open(tmp, "w") as f:
                        f.write(text)
                        f.flush()
                        os.fsync(f.fileno())
            for path, tmp in tmps:
                if rows:
                    os.replace(tmp, path)
                else:
                    path.unlink(missing_ok=True)
        finally:
            for _, tmp in tmps:
                tmp.unlink(missing_ok=True)
        return rows

    def texts(self, rows: list[dict]) -> list[tuple[Path, str]]:
        """(file, text to append) for each of the two files."""
        if self.columns is None:
            self.columns = list(rows[0].keys())
        return self._texts(rows, header=not self.csv_path.exists())

    def _texts(self, rows, header: bool):
        csv_text = (",".join(self.columns) + "\n" if header else "") + "".join(
            ",".join(_fmt(r[c]) for c in self.columns) + "\n" for r in rows)
        json_text = "".join(json.dumps(r) + "\n" for r in rows)
        return [(self.csv_path, csv_text), (self.jsonl_path, json_text)]

    def write(self, rows: list[dict]):
        """Append ``rows`` to both files, or (an OSError, e.g. a full disk) to neither: each file is
        cut back to what it held before, so only whole rows remain, and the error is raised."""
        texts = self.texts(rows)
        before = []
        try:
            for path, text in texts:
                before.append((path, path.stat().st_size if path.exists() else None))
                with open(path, "a") as f:
                    f.write(text)
                    f.flush()
                    os.fsync(f.fileno())
        except OSError:
            for path, size in before:
                with contextlib.suppress(OSError):
                    if size is None:
                        path.unlink(missing_ok=True)
                    else:
                        os.truncate(path, size)
            raise


class Start(NamedTuple):
    """What a run starts from: the checkpoints' disk line, config.json's resolved settings, and on a
    resume the checkpoint's carry, position and file and the metrics rows kept up to it."""
    disk_line: str
    resolved: dict
    rows: list
    carry: Any = None
    evaluation: int = 0
    chunk: int = 0
    checkpoint: Path | None = None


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

    def start(self, cfg, seeds, resolved_cfg, like, filled_rounds: int, resume: bool) -> Start:
        """Before compiling: the checkpoints' disk checked (``like``: the carry's shapes, its buffer
        holding at most ``filled_rounds`` rounds), config.json written (a new run, or a resume whose
        settings changed: it then says what the run goes on with, resumes.jsonl what changed), and on a
        resume the last checkpoint loaded."""
        disk_line = self.check_disk(cfg.keep_checkpoints, ckpt.size_bound(like, filled_rounds * cfg.unroll_length))
        changed = changed_settings(self.path, cfg) if resume else None
        resolved = resolved_summary(resolved_cfg)
        if not resume or changed:
            with self.guard("config.json"):
                write_config(self.path, cfg, seeds, resolved)
        if not resume:
            return Start(disk_line, resolved, [])
        carry, e0, q0, found, rows = self.resume_from(like, changed)
        return Start(disk_line, resolved, rows, carry, e0, q0, found)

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

    def evaluated(self, rows: list[dict], evaluation: int, trainer, picture, carry, keep: int) -> Path | None:
        """An evaluation's files: one whole row per seed in both metrics files (flushed and fsynced),
        its curriculum frame (returned; None for a task without a layout) and, where ``carry`` is
        given, a checkpoint (``keep`` kept)."""
        need = sum(len(t.encode()) for _, t in self.writer.texts(rows))
        with self.guard(f"the metrics rows of evaluation {evaluation}", need=need):
            self.writer.write(rows)
        frame = None
        if trainer.task.layout is not None:
            from ucgr.frames import curriculum_frame

            frames = self.path / "curriculum"
            with self.guard(f"the curriculum frame of evaluation {evaluation}", frames):
                frames.mkdir(exist_ok=True)
                frame = frames / f"eval_{evaluation:03d}.png"
                curriculum_frame(trainer, picture, frame, evaluation)
        if carry is not None:
            self.checkpoint(carry, evaluation, 0, keep)
        return frame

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

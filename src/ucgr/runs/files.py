"""A run folder's files by name, and reading them back: config.json, the metric rows (and their
writer), done.json.

A run directory holds ``config.json`` (the settings the user set, the ``seeds`` trained together,
and a ``resolved`` block: every task-dependent setting's value for this run), ``metrics.jsonl`` and
``metrics.csv`` (one row per evaluation and seed, each written whole and synced), ``summary.json``,
``checkpoints/``, ``curriculum/`` frames and ``params.msgpack``. This module names those files and
reads them back (plots, sweeps, render and benchmarks read through it); what a saved config.json
means today, and the resume rule, are :mod:`ucgr.runs.saved`'s; a run writes its files through its
``ucgr.runs.folder.RunFolder``.
"""

from __future__ import annotations

import contextlib
import json
import os
from pathlib import Path


CONFIG = "config.json"
METRICS_JSONL = "metrics.jsonl"
METRICS_CSV = "metrics.csv"
SUMMARY = "summary.json"
DONE = "done.json"   # a finished sweep cell's outcome, written after summary.json (ucgr.runs.folder.write_done)


# ------------------------------------------------------------------------------------------------
# config.json

def read_config(run_dir) -> dict | None:
    """``config.json``'s contents as saved (None where there is none)."""
    p = Path(run_dir) / CONFIG
    return json.loads(p.read_text()) if p.is_file() else None


def read_run(run_dir) -> tuple[dict, list] | None:
    """A run directory's saved settings (``config.json`` without its ``seeds`` entry) and its seeds;
    None where there is no ``config.json``. The ``resolved`` block (what the run's unset settings
    resolved to) stays in, under its name: ``saved.with_defaults`` reads it and leaves it out."""
    saved = read_config(run_dir)
    if saved is None:
        return None
    seeds = saved.pop("seeds", [saved.get("seed", 0)])
    return saved, seeds


# ------------------------------------------------------------------------------------------------
# metrics.jsonl and metrics.csv

def read_metrics(run_dir) -> list[dict]:
    """The rows of ``metrics.jsonl`` (a last row cut short, by SIGKILL, is dropped); [] where none."""
    p = Path(run_dir) / METRICS_JSONL
    if not p.exists():
        return []
    rows = []
    for line in p.read_text().splitlines():
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError:  # a row cut short: dropped
            break
    return rows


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


# ------------------------------------------------------------------------------------------------
# done.json

def read_done(run_dir) -> dict | None:
    """A finished sweep cell's outcome from its ``done.json``; None where it has none."""
    path = Path(run_dir) / DONE
    return json.loads(path.read_text()) if path.is_file() else None


__all__ = ["CONFIG", "METRICS_JSONL", "METRICS_CSV", "SUMMARY", "DONE", "read_config", "read_run",
           "read_metrics", "MetricsWriter", "read_done"]

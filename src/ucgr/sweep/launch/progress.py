"""What a sweep's driver shows while cells run elsewhere: one line per running cell (its steps and
success so far) and a total, read from the cells' own metrics files (never from a worker's output,
which a cluster keeps on the worker)."""

from __future__ import annotations

import logging
import time
from pathlib import Path

from ucgr.runs.files import read_metrics

log = logging.getLogger(__name__)


def cell_line(d: Path, steps_total: int, sets) -> tuple[str, int]:
    """``'<cell>: 40,960 / 200,000 steps, success easy 0.31'`` and the steps done (0 before the first row)."""
    rows = read_metrics(d)
    if not rows:
        return f"{d.name}: starting", 0
    last = [r for r in rows if r["eval"] == rows[-1]["eval"]]
    steps = int(last[0]["env_steps"])
    success = " ".join(f"{s} {sum(r.get(f'{s}/success', 0.0) for r in last) / len(last):.2f}" for s in sets)
    return f"{d.name}: {steps:,} / {steps_total:,} steps, success {success}", steps


class Board:
    """Prints the running cells' lines and the total when they change, at most every ``every`` seconds."""

    def __init__(self, out: Path, cells, every: float = 10.0, on: bool = True):
        self.out, self.cells, self.every, self.on = out, {c.name: c for c in cells}, every, on
        self.last_text, self.last_time = None, 0.0

    def show(self, running: set, finished: int, force: bool = False):
        if not self.on or (not force and time.monotonic() - self.last_time < self.every):
            return
        lines, done_steps = [], 0
        for name, c in self.cells.items():
            if name in running:
                line, steps = cell_line(self.out / name, c.cfg.steps, c.eval_sets)
                lines.append("  " + line)
                done_steps += steps * len(c.seeds)
        text = "\n".join(lines + [f"  total: {finished} of {len(self.cells)} cells finished, {len(running)} running; "
                                  f"{done_steps:,} steps of the running cells"])
        self.last_time = time.monotonic()
        if text != self.last_text:
            log.info(text)
            self.last_text = text


def wait_for(pending: dict, ready, outcome, cancel, out: Path, finished, status, board: Board, where: str):
    """The driver's loop for cells running elsewhere: ``pending`` maps a handle (a Ray reference, a
    submitit job) to its cell; ``ready()`` returns the handles that ended (waiting a little),
    ``outcome(h)`` a finished cell's outcome (raising if the worker itself failed), ``cancel(h)``
    stops one. Status moves queued → running when a cell's folder appears; an interrupted driver
    cancels the rest, each resumable from its last checkpoint."""
    pending, n = dict(pending), 0
    try:
        while pending:
            done = ready(list(pending))
            running = {c.name for c in pending.values() if (out / c.name / "config.json").is_file()}
            for c in pending.values():
                if c.name in running and status.cells.get(c.name, {}).get("state") == "queued":
                    status.set(c.name, state="running")
            board.show(running, n)
            for h in done:
                c = pending.pop(h)
                n += 1
                try:
                    info = outcome(h)
                except Exception as e:   # the worker failed each time (retries or requeues spent)
                    info = {"state": "failed", "error": f"{type(e).__name__}: {' '.join(str(e).split())[:300]}",
                            "wall_time": 0.0}
                finished(n, c, info)
    except BaseException:
        for h, c in pending.items():
            cancel(h)
            status.set(c.name, state="interrupted")
        log.info(f"stopping: the cells still running on {where} were cancelled; each resumes from its last "
                 f"checkpoint when the same command runs again")
        raise

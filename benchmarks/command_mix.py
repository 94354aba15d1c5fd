"""What a Navix run commanded, and what its buffer holds, by goal field, from its last checkpoint.

    python benchmarks/command_mix.py RUN_DIR [RUN_DIR ...] [--out FILE.csv]

One row per run and seed: the share of the last 2,048 commanded goals (the curriculum log the
frames are drawn from) and of the buffer's achieved goals that hold the key, hold the ball, and
have each door open (Navix `substate` goals: [row, col, nothing, key, ball, door_1 ..]). It tells
whether a curriculum commands what the task needs (on KeyCorridor: the locked door open, the ball
held) or something else that is rare (a combination of the other doors). Needs the run's
checkpoints (a sweep cell's `checkpoints/`); nothing is compiled.
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

import numpy as np

from ucgr.runs import files as rundir

from ucgr.runs import saved as saved_run
from ucgr.training.restore import open_run


def mix(run_dir: Path) -> list[dict]:
    cfg = saved_run.saved_config(rundir.read_run(run_dir)[0])
    if not cfg.env.startswith("navix") or cfg.goal != "substate":
        raise SystemExit(f"{run_dir}: a Navix run with sub-state goals is needed (got {cfg.env}, {cfg.goal})")
    trainer, state, seeds, evals, _ = open_run(run_dir)
    commanded = np.asarray(state.monitor.cmd.goals)               # (S, 2048, D)
    buf = state.carry.buffer
    rows = []
    for i, seed in enumerate(seeds):
        filled = int(buf.count[i])
        achieved = np.asarray(buf.next_goal[i, :filled]).reshape(-1, commanded.shape[-1])
        for what, g in (("commanded", commanded[i]), ("buffer", achieved)):
            row = {"run": run_dir.name, "method": cfg.method, "navix_goal": cfg.navix_goal,
                   "navix_goal_input": cfg.navix_goal_input, "seed": seed,
                   "evals": evals, "of": what, "key": g[:, 3].mean(), "ball": g[:, 4].mean()}
            row.update({f"door_{j + 1}": g[:, 5 + j].mean() for j in range(g.shape[1] - 5)})
            rows.append(row)
    return rows


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", type=Path)
    ap.add_argument("--out", type=Path, help="write the rows to this CSV file")
    args = ap.parse_args(argv)
    rows = [r for d in args.runs for r in mix(d)]
    keys = list(dict.fromkeys(k for r in rows for k in r))
    fmt = lambda v: f"{v:.3f}" if isinstance(v, (float, np.floating)) else str(v)
    out = open(args.out, "w", newline="") if args.out else sys.stdout
    w = csv.DictWriter(out, keys)
    w.writeheader()
    w.writerows({k: fmt(r[k]) if k in r else "" for k in keys} for r in rows)
    if args.out:
        out.close()


if __name__ == "__main__":
    main()

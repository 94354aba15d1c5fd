"""What each cell of a suite holds at a scale: its training state (replay buffer, networks, optimiser:
what a device keeps between updates) and a checkpoint's size at most, from shapes alone (nothing
is compiled or allocated, so the paper scale sizes on a laptop).

    python benchmarks/cell_sizes.py [--scale paper] [--suite navix ...] > benchmarks/data/cell-sizes.txt

Not the device's peak: a program's temporaries (a batch's activations, an evaluation's rollouts)
come on top; at the paper scale the buffer dominates.
"""

from __future__ import annotations

import argparse

from ucgr.sweep import sizing

from ucgr.sweep import suites
from ucgr.sweep import plan as sw


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--scale", default="paper")
    ap.add_argument("--suite", action="append", default=None)
    a = ap.parse_args(argv)
    print("| suite | cell | seeds | steps | training state (GiB) | checkpoint (GiB) |")
    print("|---|---|---|---|---|---|")
    for suite in a.suite or list(suites.SUITES):
        cells, _ = sw.suite_cells(suite, a.scale)
        seen = set()
        for c in cells:
            key = (c.cfg.env, c.cfg.goal)
            if key in seen:    # methods share a cell's shapes but for a strategy's small state
                continue
            seen.add(key)
            size = sizing.cell_size(c.cfg, c.seeds)
            print(f"| {suite} | {c.cfg.env} {c.cfg.goal} | {len(c.seeds)} | {c.cfg.steps:,} | "
                  f"{size.state / 2 ** 30:.2f} | {size.checkpoint / 2 ** 30:.2f} |")


if __name__ == "__main__":
    main()

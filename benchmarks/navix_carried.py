"""What a Navix run practised: the share of its buffered transitions with the key, or the ball, carried.

    python benchmarks/navix_carried.py RUN_DIR [RUN_DIR...]

Reloads the newest checkpoint of each RUN_DIR (a `ucgr train` run or one sweep cell, every seed)
and maps each seed's whole replay buffer through the task's sub-state goal map, whose carried
one-hot is (nothing, key, ball). Printed per seed and as mean ± std over seeds. Meant for the
KeyCorridor tasks, where success needs the ball carried and the ball sits behind a locked door.
"""

import sys
from pathlib import Path

import jax
import numpy as np

from ucgr import checkpoint as ckpt
from ucgr.rundir import read_run, saved_config
from ucgr.envs import from_config
from ucgr.loop import make_train


def carried_shares(run_dir: Path):
    """[(seed, key share, ball share, buffered rows)] from the run's newest checkpoint."""
    saved, seeds = read_run(run_dir)
    cfg = saved_config(saved)
    trainer = make_train(cfg)
    keys = jax.vmap(jax.random.PRNGKey)(np.asarray(seeds, np.uint32))
    carry, *_ = ckpt.load_latest(run_dir / "checkpoints", jax.eval_shape(trainer.init_seeds, keys))
    goal_of = jax.jit(from_config(cfg.replace(goal="substate")).goal_of)  # carried one-hot at [2:5]
    buf, out = carry.buffer, []
    for i, seed in enumerate(seeds):
        rows = int(np.asarray(buf.count)[i])
        g = np.asarray(goal_of(np.asarray(buf.obs[i][:rows]).reshape(-1, buf.obs.shape[-1])))
        out.append((seed, float(g[:, 3].mean()), float(g[:, 4].mean()), rows))
    return out


def main():
    for d in map(Path, sys.argv[1:]):
        got = carried_shares(d)
        key, ball = np.array([g[1] for g in got]), np.array([g[2] for g in got])
        per_seed = "; ".join(f"seed {s}: key {k:.1%}, ball {b:.2%}" for s, k, b, _ in got)
        print(f"{d.name}: {per_seed} | key {key.mean():.1%} ± {key.std():.1%}, "
              f"ball {ball.mean():.2%} ± {ball.std():.2%} ({got[0][3]:,} rows per seed)")


if __name__ == "__main__":
    main()

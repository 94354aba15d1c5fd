"""A finished run's final parameters evaluated with each evaluation policy: the actor's most likely
action (`greedy`, the default) and the critic's best action (`critic`, argmax_a f(s, a, g)).

    python benchmarks/navix_eval_policy.py RUN_DIR [RUN_DIR...] [--policies greedy,critic]

Reads each RUN_DIR's params.msgpack (every seed's critic and actor, written when a run finishes),
so it works after the checkpoints are deleted. The networks are rebuilt from the run's config.json;
only the replay buffer and prefill are shrunk, which the evaluation does not read. Prints each
seed's easy-set success and the mean ± std over seeds, per policy.
"""

import argparse
from pathlib import Path

import jax
import numpy as np
from ucgr.rundir import read_run, saved_config
from ucgr.runner import load_params
from ucgr.loop import make_train


def evaluate_params(run_dir: Path, policy: str) -> dict:
    """{metric: (seeds,) array} of one evaluation of the run's final parameters under ``policy``."""
    saved, seeds = read_run(run_dir)
    cfg = saved_config(saved)
    cfg = cfg.replace(eval_policy=policy, buffer_size=4 * cfg.batch_size, prefill_steps=cfg.batch_size)
    trainer = make_train(cfg)
    keys = jax.vmap(jax.random.PRNGKey)(np.asarray(seeds, np.uint32))
    carry = jax.jit(jax.vmap(trainer.fresh))(keys)
    carry = carry._replace(learner=load_params(run_dir / "params.msgpack", carry.learner))
    _, metrics, _ = jax.jit(jax.vmap(trainer.evaluate))(carry)
    return {k: np.asarray(v) for k, v in metrics.items()}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("run_dirs", nargs="+", type=Path)
    ap.add_argument("--policies", default="greedy,critic")
    args = ap.parse_args()
    for d in args.run_dirs:
        parts = []
        for policy in args.policies.split(","):
            s = evaluate_params(d, policy)["easy/success"]
            parts.append(f"{policy} {s.mean():.3f} ± {s.std():.3f} ({' '.join(f'{v:.2f}' for v in s)})")
        print(f"{d.name}: " + " | ".join(parts), flush=True)


if __name__ == "__main__":
    main()

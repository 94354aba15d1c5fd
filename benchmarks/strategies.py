"""Training throughput of crl, ucgr and mega at identical settings (printed figures, not a test).

    .venv/bin/python benchmarks/strategies.py [--env pointmaze-u] [--rounds 16] [--reps 5]

Each figure is the median of ``reps`` timed calls of ``rounds`` training rounds, after a warm-up
call that compiles; compilation time is reported apart.
"""
import argparse
import json
import time

import jax

from ucgr.config import Config
from ucgr.train import make_train


def bench(cfg, rounds, reps):
    tr = make_train(cfg)
    t0 = time.perf_counter()
    c = jax.block_until_ready(jax.jit(tr.init)(jax.random.PRNGKey(0)))
    f = jax.jit(tr.run_rounds, static_argnums=2)
    c = jax.block_until_ready(f(c, 0, rounds))
    compile_s = time.perf_counter() - t0
    ts = []
    for i in range(reps):
        t = time.perf_counter()
        c = jax.block_until_ready(f(c, (i + 1) * rounds, rounds))
        ts.append(time.perf_counter() - t)
    med = sorted(ts)[len(ts) // 2]
    return {"steps_per_sec": rounds * cfg.steps_per_round / med, "compile_s": compile_s, "median_s": med}


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--env", default="pointmaze-u")
    p.add_argument("--rounds", type=int, default=16)
    p.add_argument("--reps", type=int, default=5)
    a = p.parse_args()
    out = {}
    for m in ("crl", "ucgr", "mega"):
        out[m] = bench(Config(env=a.env, method=m), a.rounds, a.reps)
        print(f"{m:5s} {out[m]['steps_per_sec']:>9,.0f} env steps/s  (compile+first call {out[m]['compile_s']:.1f}s)",
              flush=True)
    for m in ("ucgr", "mega"):
        print(f"{m}/crl = {out[m]['steps_per_sec'] / out['crl']['steps_per_sec']:.3f}")
    print(json.dumps(out))


if __name__ == "__main__":
    main()

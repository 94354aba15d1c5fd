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


def prepare(cfg, rounds):
    tr = make_train(cfg)
    t0 = time.perf_counter()
    c = jax.block_until_ready(jax.jit(tr.init)(jax.random.PRNGKey(0)))
    f = jax.jit(tr.run_rounds, static_argnums=2)
    c = jax.block_until_ready(f(c, 0, rounds))
    return {"f": f, "c": c, "compile_s": time.perf_counter() - t0, "times": [], "spr": cfg.steps_per_round}


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--env", default="pointmaze-u")
    p.add_argument("--rounds", type=int, default=16)
    p.add_argument("--reps", type=int, default=5)
    a = p.parse_args()
    methods = ("crl", "ucgr", "mega")
    runs = {m: prepare(Config(env=a.env, method=m), a.rounds) for m in methods}
    # Interleave the methods' repetitions so that load from elsewhere hits them alike.
    for i in range(a.reps):
        for m in methods:
            r = runs[m]
            t = time.perf_counter()
            r["c"] = jax.block_until_ready(r["f"](r["c"], (i + 1) * a.rounds, a.rounds))
            r["times"].append(time.perf_counter() - t)
    out = {}
    for m in methods:
        r = runs[m]
        med = sorted(r["times"])[len(r["times"]) // 2]
        out[m] = {"steps_per_sec": a.rounds * r["spr"] / med, "compile_s": r["compile_s"], "median_s": med}
        print(f"{m:5s} {out[m]['steps_per_sec']:>9,.0f} env steps/s  (compile+first call {r['compile_s']:.1f}s)",
              flush=True)
    for m in ("ucgr", "mega"):
        print(f"{m}/crl = {out[m]['steps_per_sec'] / out['crl']['steps_per_sec']:.3f}")
    print(json.dumps(out))


if __name__ == "__main__":
    main()

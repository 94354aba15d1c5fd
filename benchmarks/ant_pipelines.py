"""Compile time and random-action env steps/s of the ant maze for one Brax pipeline.

    python benchmarks/ant_pipelines.py PIPELINE [--envs 256] [--steps 50] [--maze u]

Prints one JSON line: compile seconds, steps/s, and the fraction of envs that fell (terminated)
or went non-finite over the timed steps (a stability check).
"""

import argparse
import json
import os
import time

os.environ.setdefault("JAX_PLATFORMS", "cpu")

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402

from ucgr.envs.ant_maze import make_ant_maze  # noqa: E402
from ucgr.envs.layouts import BUILTIN  # noqa: E402

p = argparse.ArgumentParser()
p.add_argument("pipeline")
p.add_argument("--envs", type=int, default=256)
p.add_argument("--steps", type=int, default=50)
p.add_argument("--maze", default="u")
a = p.parse_args()

t0 = time.perf_counter()
task = make_ant_maze(BUILTIN[a.maze], pipeline=a.pipeline)
build_s = time.perf_counter() - t0


@jax.jit
def run(key):
    env = jax.vmap(task.reset)(jax.random.split(key, a.envs))

    def body(s, k):
        env, fell = s
        act = jax.random.uniform(k, (a.envs, 8), minval=-1, maxval=1)
        env, term = jax.vmap(task.step)(env, act)
        return (env, fell | term), None

    (env, fell), _ = jax.lax.scan(body, (env, jnp.zeros(a.envs, bool)), jax.random.split(key, a.steps))
    return env.obs, fell


t0 = time.perf_counter()
lowered = run.lower(jax.random.PRNGKey(0))
compiled = lowered.compile()
compile_s = time.perf_counter() - t0
jax.block_until_ready(compiled(jax.random.PRNGKey(1)))
times = []
for r in range(3):
    t0 = time.perf_counter()
    obs, fell = jax.block_until_ready(compiled(jax.random.PRNGKey(2 + r)))
    times.append(time.perf_counter() - t0)
med = sorted(times)[1]
print(json.dumps({"pipeline": a.pipeline, "maze": a.maze, "envs": a.envs, "build_s": round(build_s, 2),
                  "compile_s": round(compile_s, 1), "steps_per_s": round(a.envs * a.steps / med),
                  "fell_frac": float(fell.mean()), "finite": bool(jnp.all(jnp.isfinite(obs))),
                  "z_mean": float(obs[:, 2].mean())}))

"""Random-action env steps/s of antmaze-u (the task: merged walls with the cheaper exact contacts of
ucgr.envs.ant_contacts; merged walls with MJX's and Brax's own contacts; one box per wall cell)
against Brax's plain ant, same pipeline, in one process, so that load from elsewhere hits them alike.

    python benchmarks/ant_walls.py [--maze u] [--envs 256] [--steps 50] [--pipeline spring] [--reps 3]

Prints one line per variant (compile s, env steps/s, fraction of envs that fell) and the ratios to
the plain ant. Issue 19 asks for antmaze-u at >= 0.5 of the plain ant's rate.
"""

import argparse
import contextlib
import io
import os
import time

os.environ.setdefault("JAX_PLATFORMS", "cpu")

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402

from ucgr.envs.ant_maze import make_ant_maze, wall_boxes  # noqa: E402
from ucgr.envs.layouts import BUILTIN  # noqa: E402

p = argparse.ArgumentParser()
p.add_argument("--maze", default="u")
p.add_argument("--envs", type=int, default=256)
p.add_argument("--steps", type=int, default=50)
p.add_argument("--pipeline", default="spring")
p.add_argument("--reps", type=int, default=3)
a = p.parse_args()


def maze_variant(merge, fast=True):
    task = make_ant_maze(BUILTIN[a.maze], pipeline=a.pipeline, merge_walls=merge, fast_contacts=fast)
    return task.reset, lambda s, act: task.step(s, act)


def plain_ant():
    with contextlib.redirect_stdout(io.StringIO()):
        from brax import envs
    env = envs.get_environment("ant", backend=a.pipeline)
    return env.reset, lambda s, act: (env.step(s, act), s.done > 0)


def compiled(reset, step):
    @jax.jit
    def run(key):
        s = jax.vmap(reset)(jax.random.split(key, a.envs))

        def body(c, k):
            s, fell = c
            s, term = jax.vmap(step)(s, jax.random.uniform(k, (a.envs, 8), minval=-1, maxval=1))
            return (s, fell | term), None

        (_, fell), _ = jax.lax.scan(body, (s, jnp.zeros(a.envs, bool)), jax.random.split(key, a.steps))
        return fell

    t0 = time.perf_counter()
    fn = run.lower(jax.random.PRNGKey(0)).compile()
    return fn, time.perf_counter() - t0


lay = BUILTIN[a.maze]
variants = {f"antmaze-{a.maze} merged walls ({len(wall_boxes(lay))} boxes), fast contacts": maze_variant(True),
            f"antmaze-{a.maze} merged walls, MJX's contacts": maze_variant(True, fast=False),
            f"antmaze-{a.maze} one box per wall cell ({int(lay.walls.sum())} boxes), MJX's": maze_variant(False, False),
            "brax ant (no walls)": plain_ant()}
runs = {name: compiled(*fns) for name, fns in variants.items()}
times = {name: [] for name in runs}
for r in range(a.reps + 1):            # interleaved; the first pass warms up
    for name, (fn, _) in runs.items():
        t0 = time.perf_counter()
        fell = jax.block_until_ready(fn(jax.random.PRNGKey(r)))
        if r:
            times[name].append(time.perf_counter() - t0)
rate = {name: a.envs * a.steps / sorted(t)[len(t) // 2] for name, t in times.items()}
plain = rate["brax ant (no walls)"]
for name, (fn, compile_s) in runs.items():
    print(f"{name:58s} compile {compile_s:6.1f} s  {rate[name]:>8,.0f} env steps/s  "
          f"{rate[name] / plain:.2f} of the plain ant")

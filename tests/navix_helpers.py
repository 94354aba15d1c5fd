"""Helpers the Navix tests share (not part of the package)."""

import jax
import jax.numpy as jnp
import numpy as np

from ucgr.envs.navix.build import REPLAY_CHUNK, build_task, compile_once, planner_world
from ucgr.envs.navix.draws import make_reset
from ucgr.envs.navix.features import cell_codes
from ucgr.envs.navix.planner import plan_solution
from ucgr.envs.navix.registry import DONE


def solve_draws(name: str, keys):
    """The scripted planner on each draw of ``keys`` (n,), replayed in the real dynamics, all draws
    at once. Returns (start states (batched NavixState, numpy), plans (n lists of actions), obs after
    every action (n, T, obs_dim), T the longest plan rounded up to 128 and padded with no-ops)."""
    built = build_task(name, 0)
    keys = jnp.asarray(keys)
    starts = jax.device_get(compile_once(jax.vmap(make_reset(built)), keys)(keys))
    plans = []
    for i in range(keys.shape[0]):
        ts = jax.tree.map(lambda x: x[i], starts.timestep)
        sym = cell_codes(starts.obs[i], built.H, built.W, np).reshape(built.H, built.W, 3)
        plans.append(plan_solution(planner_world(ts, sym, built.ball_name, built.goal_name), built.family))
    T = -(-max(len(p) for p in plans) // REPLAY_CHUNK) * REPLAY_CHUNK
    acts = np.full((len(plans), T), DONE, np.int32)
    for i, p in enumerate(plans):
        acts[i, :len(p)] = p

    def run(start, a):
        def body(st, x):
            st2, _ = built.step(st, x)
            return st2, st2.obs
        return jax.lax.scan(body, start, a)[1]

    obs = jax.device_get(compile_once(jax.vmap(run), starts, jnp.asarray(acts))(starts, jnp.asarray(acts)))
    return starts, plans, obs

"""A Navix task as a distribution of layouts (``navix_layouts=random``): a new draw at every reset.

``make_reset`` calls Navix's own reset with the episode's key and applies the same fixes as the
fixed draw (``dynamics._fix_initial``); ``solved_view`` turns a start observation into that of a
state that solves its draw, from which the episode's evaluation goal is read; ``reachable`` says
whether a goal can be achieved in a state's layout. All but ``layout_of`` (pictures, host side) are
jittable functions of the observation or state, so the training loop computes them inside its one
compiled program. ``solve_draws`` is
the host-side check that the scripted planner solves draws in the real dynamics (tests).
See docs/navix.md, "Layouts".
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ucgr.envs.navix.build import REPLAY_CHUNK, _build, _compile_once, _world_of, grid_layout
from ucgr.envs.navix.dynamics import NavixState, _cast_like, _observe
from ucgr.envs.navix.planner import _plan
from ucgr.envs.navix.registry import (CHANNEL_MAX, DONE, TAG_BALL, TAG_DOOR, TAG_FLOOR, TAG_GOAL, TAG_KEY,
                                      TAG_PLAYER, TAG_WALL)

LOCKED = 2      # a door's symbolic state: 0 open, 1 closed, 2 locked


def make_reset(b):
    """reset(key) -> NavixState of the draw Navix's reset makes from ``key`` (``b``: a ``build._Built``
    of the task). A FourRooms draw whose start is its goal tile (Navix samples both cells with
    replacement; MiniGrid never does) is drawn again from the key folded with 1, until they differ."""
    H, W = b.H, b.W

    def coincide(carry):
        ents = carry[1].state.entities
        return jnp.all(ents["player"].position.reshape(-1) == ents[b.goal_name].position.reshape(-1))

    def again(carry):
        k = jax.random.fold_in(carry[0], 1)
        return k, b.draw(k)[0]

    def reset(key):
        ts = b.draw(key)[0]
        if b.family == "fourrooms":
            ts = jax.lax.while_loop(coincide, again, (key, ts))[1]
        ts = _cast_like(ts, b.init_ts)
        return NavixState(ts, _observe(ts.state, H, W))

    return reset


def _codes(obs, H, W):
    """(..., H * W, 3) int32 tag, colour and state of every cell, from the scaled observation."""
    g = jnp.round(jnp.asarray(obs, jnp.float32).reshape(obs.shape[:-1] + (H * W, 3)) * CHANNEL_MAX)
    return g.astype(jnp.int32)


def solved_view(b):
    """start obs (H*W*3,) -> the obs of a state that solves its draw: the player on the target cell
    (the goal tile; KeyCorridor: the ball's cell, the ball then held) facing as it started, the key
    held in DoorKey (gone from the grid), every locked door open. Decoded, it is the evaluation
    goal: the cell and what is held are what success compares."""
    H, W = b.H, b.W
    target_tag = TAG_BALL if b.family == "keycorridor" else TAG_GOAL
    floor = jnp.asarray([TAG_FLOOR, 0, 0], jnp.int32)

    def view(obs):
        g = _codes(obs, H, W)
        tag = g[:, 0]
        p, t = jnp.argmax(tag == TAG_PLAYER), jnp.argmax(tag == target_tag)
        player = jnp.stack([jnp.asarray(TAG_PLAYER, jnp.int32), jnp.asarray(0, jnp.int32), g[p, 2]])
        g = g.at[p].set(floor)
        if b.family == "doorkey":
            g = jnp.where((tag == TAG_KEY)[:, None], floor, g)
        g = g.at[t].set(player)
        g = g.at[:, 2].set(jnp.where((g[:, 0] == TAG_DOOR) & (g[:, 2] == LOCKED), 0, g[:, 2]))
        return (g.astype(jnp.float32) / jnp.asarray(CHANNEL_MAX)).reshape(-1)

    return view


def reachable(b, substate_of):
    """(state, goal) -> whether the goal can be achieved in the state's layout: it holds the ball
    (achieved anywhere), or its cell is not a wall in that layout. Exact for these tasks: once the
    doors are open every non-wall cell is connected, and the key or ball can be carried to any of
    them. ``substate_of``: goal -> its substate (the goal itself, or the decoded full goal)."""
    H, W = b.H, b.W

    def fn(state, goal):
        sub = substate_of(goal)
        cell = jnp.round(sub[..., :2]).astype(jnp.int32)
        i = jnp.clip(cell[..., 0], 0, H - 1) * W + jnp.clip(cell[..., 1], 0, W - 1)
        wall = _codes(state.obs, H, W)[i, 0] == TAG_WALL
        return (sub[..., 4] > 0.5) | ~wall

    return fn


def layout_of(b):
    """start obs (H*W*3,), numpy -> the Layout of its draw (host side: pictures of episodes)."""
    def fn(obs):
        tag = np.round(np.asarray(obs, np.float32).reshape(b.H, b.W, 3)[..., 0] * CHANNEL_MAX[0]).astype(np.int32)
        start = tuple(int(v) for v in np.argwhere(tag == TAG_PLAYER)[0])
        return grid_layout("draw", tag == TAG_WALL, start)

    return fn


def solve_draws(name: str, keys):
    """The scripted planner on each draw of ``keys`` (n,), replayed in the real dynamics, all draws
    at once. Returns (start states (batched NavixState, numpy), plans (n lists of actions), obs after
    every action (n, T, obs_dim), T the longest plan rounded up to 128 and padded with no-ops)."""
    b = _build(name, 0)
    keys = jnp.asarray(keys)
    starts = jax.device_get(_compile_once(jax.vmap(make_reset(b)), keys)(keys))
    plans = []
    for i in range(keys.shape[0]):
        ts = jax.tree.map(lambda x: x[i], starts.timestep)
        sym = np.round(starts.obs[i].reshape(b.H, b.W, 3) * CHANNEL_MAX).astype(np.int32)
        plans.append(_plan(_world_of(ts, sym, b.ball_name, b.goal_name), b.family))
    T = -(-max(len(p) for p in plans) // REPLAY_CHUNK) * REPLAY_CHUNK
    acts = np.full((len(plans), T), DONE, np.int32)
    for i, p in enumerate(plans):
        acts[i, :len(p)] = p

    def run(start, a):
        def body(st, x):
            st2, _ = b.step(st, x)
            return st2, st2.obs
        return jax.lax.scan(body, start, a)[1]

    obs = jax.device_get(_compile_once(jax.vmap(run), starts, jnp.asarray(acts))(starts, jnp.asarray(acts)))
    return starts, plans, obs

"""A Navix task as a distribution of layouts (``navix_layouts=random``): a new draw at every reset.

``make_reset`` calls Navix's own reset with the episode's key and applies the same fixes as the
fixed draw (``dynamics._fix_initial``); ``solved_view`` turns a start observation into that of a
state that solves its draw, from which the episode's evaluation goal is read; ``reachable`` says
whether a goal can be achieved in a state's layout. All but ``layout_of`` (pictures, host side) are
jittable functions of the observation or state, so the training loop computes them inside its one
compiled program. See docs/navix.md, "Layouts".
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ucgr.envs.navix.build import BuiltTask, grid_layout
from ucgr.envs.navix.dynamics import NavixState, cast_like, observe
from ucgr.envs.navix.features import cell_codes
from ucgr.envs.navix.registry import (CHANNEL_MAX, TAG_BALL, TAG_DOOR, TAG_FLOOR, TAG_GOAL, TAG_KEY, TAG_PLAYER,
                                      TAG_WALL, Substate)

LOCKED = 2      # a door's symbolic state: 0 open, 1 closed, 2 locked


def make_reset(built: BuiltTask):
    """reset(key) -> NavixState of the draw Navix's reset makes from ``key`` (``built``: the task's
    ``BuiltTask``). A FourRooms draw whose start is its goal tile (Navix samples both cells with
    replacement; MiniGrid never does) is drawn again from the key folded with 1, until they differ."""
    H, W = built.H, built.W

    def coincide(carry):
        ents = carry[1].state.entities
        return jnp.all(ents["player"].position.reshape(-1) == ents[built.goal_name].position.reshape(-1))

    def again(carry):
        k = jax.random.fold_in(carry[0], 1)
        return k, built.draw(k)[0]

    def reset(key):
        ts = built.draw(key)[0]
        if built.family == "fourrooms":
            ts = jax.lax.while_loop(coincide, again, (key, ts))[1]
        ts = cast_like(ts, built.init_ts)
        return NavixState(ts, observe(ts.state, H, W))

    return reset


def solved_view(built: BuiltTask):
    """start obs (H*W*3,) -> the obs of a state that solves its draw: the player on the target cell
    (the goal tile; KeyCorridor: the ball's cell, the ball then held) facing as it started, the key
    held in DoorKey (gone from the grid), every locked door open. Decoded, it is the evaluation
    goal: the cell and what is held are what success compares."""
    H, W = built.H, built.W
    target_tag = TAG_BALL if built.family == "keycorridor" else TAG_GOAL
    floor = jnp.asarray([TAG_FLOOR, 0, 0], jnp.int32)

    def view(obs):
        g = cell_codes(obs, H, W)
        tag = g[:, 0]
        p, t = jnp.argmax(tag == TAG_PLAYER), jnp.argmax(tag == target_tag)
        player = jnp.stack([jnp.asarray(TAG_PLAYER, jnp.int32), jnp.asarray(0, jnp.int32), g[p, 2]])
        g = g.at[p].set(floor)
        if built.family == "doorkey":
            g = jnp.where((tag == TAG_KEY)[:, None], floor, g)
        g = g.at[t].set(player)
        g = g.at[:, 2].set(jnp.where((g[:, 0] == TAG_DOOR) & (g[:, 2] == LOCKED), 0, g[:, 2]))
        return (g.astype(jnp.float32) / jnp.asarray(CHANNEL_MAX)).reshape(-1)

    return view


def reachable(built: BuiltTask, substate_of):
    """(state, goal) -> whether the goal can be achieved in the state's layout: it holds the ball
    (achieved anywhere), or its cell is not a wall in that layout. Exact for these tasks: once the
    doors are open every non-wall cell is connected, and the key or ball can be carried to any of
    them. ``substate_of``: goal -> its substate (the goal itself, or the decoded full goal)."""
    H, W = built.H, built.W

    def fn(state, goal):
        sub = substate_of(goal)
        cell = jnp.round(sub[..., Substate.CELL]).astype(jnp.int32)
        i = jnp.clip(cell[..., 0], 0, H - 1) * W + jnp.clip(cell[..., 1], 0, W - 1)
        wall = cell_codes(state.obs, H, W)[i, 0] == TAG_WALL
        return (sub[..., Substate.BALL] > 0.5) | ~wall

    return fn


def sample_codes(built: BuiltTask, n: int, seed: int = 0) -> np.ndarray:
    """The codes ``(n, H*W, 3)`` int32 of ``n`` draws of Navix's reset, from the keys
    ``PRNGKey(seed * n + i)``, i < n: the task's compiled reset called once per key (about 0.1 to
    1 ms each, nothing compiled)."""
    # PRNGKey(s) is [0, s] (threefry, s < 2**32), written here so that no key function compiles
    keys = np.stack([np.zeros(n), int(seed) * int(n) + np.arange(int(n))], axis=-1).astype(np.uint32)
    assert np.array_equal(keys[0], np.asarray(jax.random.PRNGKey(int(seed) * int(n))))
    syms = [built.draw_once(k)[1] for k in keys]
    return np.stack(jax.device_get(syms)).astype(np.int32).reshape(int(n), built.H * built.W, 3)


def layout_of(built: BuiltTask):
    """start obs (H*W*3,), numpy -> the Layout of its draw (host side: pictures of episodes)."""
    def fn(obs):
        tag = cell_codes(np.asarray(obs), built.H, built.W, np)[:, 0].reshape(built.H, built.W)
        start = tuple(int(v) for v in np.argwhere(tag == TAG_PLAYER)[0])
        return grid_layout("draw", tag == TAG_WALL, start)

    return fn

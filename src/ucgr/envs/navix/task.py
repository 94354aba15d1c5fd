"""``make_navix``: a built Navix layout as a :class:`~ucgr.envs.base.Task`.

Assembles the goal spaces (substate, full), success, distance, the evaluation goal and the
network input coding on top of :mod:`ucgr.envs.navix.build`. The rules are described in docs/navix.md.
"""

from __future__ import annotations

from typing import Optional

import jax
import jax.numpy as jnp
import numpy as np

from ucgr.envs.base import Task
from ucgr.envs.navix.build import _build
from ucgr.envs.navix.dynamics import NavixState
from ucgr.envs.navix.features import (OBS_CODINGS, _decoder, cell_onehot_goal, compact_features,
                                      onehot_features, player_features)
from ucgr.envs.navix.registry import (CHANNEL_MAX, GOAL_SPACES, NAVIX_GOAL_INPUTS, NAVIX_GOALS, NUM_ACTIONS, _spec,
                                      default_episode_length, navix_id)


def make_navix(name: str, goal: str = "substate", *, layout_seed: int = 0,
               episode_length: Optional[int] = None, obs_coding: str = "compact",
               goal_fields: str = NAVIX_GOALS[0], goal_input: str = NAVIX_GOAL_INPUTS[0]) -> Task:
    """Build the Navix task ``name`` (see :func:`names`) in goal space ``goal``.

    ``layout_seed`` picks the one fixed layout (``PRNGKey(layout_seed)`` for Navix's reset);
    ``episode_length`` defaults to MiniGrid's value for the task (docs/navix.md);
    ``obs_coding`` is what the networks see of the grid: ``"onehot"`` (:func:`onehot_features`),
    ``"onehot+player"`` (that and :func:`player_features`), ``"compact"`` (:func:`compact_features`)
    or ``"scaled"`` (the observation itself); ``goal_fields`` what a ``substate`` goal holds:
    ``"cell+held+doors"`` (the player's cell, what it holds, each door's open flag) or
    ``"cell+held"`` (without the doors, which success never compares); ``goal_input`` how the
    networks see a ``substate`` goal: ``"raw"`` (its numbers), ``"onehot"`` (the cell's row and column
    one-hot, as the compact input codes the player's) or ``"onehot+raw"`` (both).
    """
    if obs_coding not in OBS_CODINGS:
        raise ValueError(f"obs_coding must be one of {OBS_CODINGS}, got {obs_coding!r}")
    if goal not in GOAL_SPACES:
        raise ValueError(f"Navix goal space must be one of {GOAL_SPACES}, got {goal!r}")
    if goal_fields not in NAVIX_GOALS:
        raise ValueError(f"goal_fields must be one of {NAVIX_GOALS}, got {goal_fields!r}")
    if goal_input not in NAVIX_GOAL_INPUTS:
        raise ValueError(f"goal_input must be one of {NAVIX_GOAL_INPUTS}, got {goal_input!r}")
    _spec(name)
    if episode_length is None:
        episode_length = default_episode_length(name)
    episode_length = int(episode_length)
    if episode_length <= 0:
        raise ValueError(f"episode_length must be positive, got {episode_length}")
    b = _build(name, int(layout_seed))
    H, W = b.H, b.W
    obs_dim = H * W * 3
    decode = _decoder(b)
    init_ts, init_obs = b.init_ts, b.init_obs

    def reset(key):
        del key  # one fixed layout and start (docs/navix.md)
        return NavixState(jax.tree.map(jnp.asarray, init_ts), jnp.asarray(init_obs))

    def rule(a, g):
        """success between two substate vectors."""
        same_cell = jnp.all(jnp.round(a[..., :2]) == jnp.round(g[..., :2]), axis=-1)
        g_key, g_ball = g[..., 3] > 0.5, g[..., 4] > 0.5
        a_key, a_ball = a[..., 3] > 0.5, a[..., 4] > 0.5
        return jnp.where(g_ball, a_ball, same_cell & (~g_key | a_key))

    def manhattan(a, g):
        return jnp.sum(jnp.abs(a[..., :2] - g[..., :2]), axis=-1)

    if goal == "substate":
        # The door flags make every combination of open doors a goal of its own; without them a
        # goal is a cell and what is held, the two things success compares.
        goal_dim = 5 + max(1, len(b.door_cells)) if goal_fields == "cell+held+doors" else 5

        def goal_of(obs):
            return decode(obs)[..., :goal_dim]

        def success(obs, g):
            return rule(decode(obs), g)

        def distance(obs, g):
            return manhattan(decode(obs), g)

        def goal_xy(g):
            return jnp.asarray(g, jnp.float32)[..., :2]

        base = np.asarray(jax.jit(decode)(init_obs))

        def xy_to_goal(xy):
            xy = jnp.asarray(xy, jnp.float32)[..., :2]
            rest = jnp.broadcast_to(jnp.asarray(base[2:goal_dim]), xy.shape[:-1] + base[2:goal_dim].shape)
            return jnp.concatenate([xy, rest], axis=-1)

        full_distance = None
        solved = np.asarray(jax.jit(goal_of)(b.solved_obs), np.float32)
    else:
        goal_dim = obs_dim

        def goal_of(obs):
            return jnp.asarray(obs, jnp.float32)

        def success(obs, g):
            return rule(decode(obs), decode(g))

        def distance(obs, g):
            return manhattan(decode(obs), decode(g))

        def goal_xy(g):
            return decode(g)[..., :2]

        def full_distance(obs, g):
            sa = jnp.round(jnp.asarray(obs, jnp.float32).reshape(obs.shape[:-1] + (H * W, 3)) * CHANNEL_MAX)
            sg = jnp.round(jnp.asarray(g, jnp.float32).reshape(g.shape[:-1] + (H * W, 3)) * CHANNEL_MAX)
            return jnp.sum(jnp.any(sa != sg, axis=-1), axis=-1).astype(jnp.float32)

        xy_to_goal = None
        solved = np.asarray(b.solved_obs, np.float32)

    eval_set = solved[None].astype(np.float32)
    if obs_coding == "onehot":
        features = lambda x: onehot_features(x, H, W)
    elif obs_coding == "onehot+player":
        features = lambda x: jnp.concatenate([onehot_features(x, H, W), player_features(x, H, W)], -1)
    elif obs_coding == "compact":
        features = lambda x: compact_features(x, b)
    else:
        features = None
    return Task(
        name=name,
        goal_space=goal,
        obs_dim=obs_dim,
        goal_dim=goal_dim,
        action_dim=NUM_ACTIONS,
        discrete=True,
        episode_length=episode_length,
        reset=reset,
        step=b.step,
        goal_of=goal_of,
        success=success,
        distance=distance,
        goal_xy=goal_xy,
        eval_goals={"easy": eval_set, "hard": eval_set},
        full_distance=full_distance,
        layout=b.layout,
        cell_size=1.0,
        start_xy=np.asarray(b.start, np.float32),
        xy_to_goal=xy_to_goal,
        obs_features=features,
        goal_features=features if goal == "full" else (
            None if goal_input == "raw" else cell_onehot_goal(H, W, keep_raw=goal_input == "onehot+raw")),
        obs_levels=np.tile(CHANNEL_MAX, H * W),
        goal_levels=np.tile(CHANNEL_MAX, H * W) if goal == "full" else None,
        notes=(f"{navix_id(name)}, one fixed layout (layout_seed={layout_seed}); one evaluation "
               f"goal: easy and hard are the same set; scripted solution {len(b.plan)} actions; "
               f"episodes end at the time limit only"),
    )


"""``make_navix``: a Navix task as a :class:`~ucgr.envs.base.Task`, on one fixed draw or on a new
draw every episode.

Assembles the goal spaces (substate, full), success, distance, the evaluation goal (the scripted
solution's on a fixed draw, ``Task.episode_goal`` where layouts are drawn) and the network input
coding on top of :mod:`ucgr.envs.navix.build` and :mod:`ucgr.envs.navix.draws`. The rules are
described in docs/navix.md.
"""

from __future__ import annotations

from typing import Optional

import jax
import jax.numpy as jnp
import numpy as np

from ucgr.envs.base import Task
from ucgr.envs.navix import draws
from ucgr.envs.navix.build import _build
from ucgr.envs.navix.dynamics import NavixState
from ucgr.envs.navix.features import (OBS_CODINGS, _decoder, cell_onehot_goal, compact_features,
                                      onehot_features, player_features)
from ucgr.envs.navix.registry import (CHANNEL_MAX, GOAL_SPACES, NAVIX_GOAL_INPUTS, NAVIX_GOALS, NAVIX_LAYOUTS,
                                      NUM_ACTIONS, _spec, default_episode_length, family, navix_id)
from ucgr.envs.spec import NAVIX_LAYOUT_DEFAULTS


def make_navix(name: str, goal: str = "substate", *, layout_seed: int = 0,
               episode_length: Optional[int] = None, obs_coding: Optional[str] = None,
               goal_fields: Optional[str] = None, goal_input: str = NAVIX_GOAL_INPUTS[0],
               layouts: str = NAVIX_LAYOUTS[0]) -> Task:
    """Build the Navix task ``name`` (see :func:`names`) in goal space ``goal``.

    ``layouts``: ``"random"``, a new draw of Navix's reset with every episode's key (Empty, one
    fixed map in Navix, is the same either way), or ``"fixed"``, the one draw of
    ``layout_seed`` (``PRNGKey(layout_seed)`` for Navix's reset); under random ``layout_seed`` only
    picks the draw that ``layout``, ``start_xy`` and ``eval_goals`` describe (pictures);
    ``episode_length`` defaults to MiniGrid's value for the task (docs/navix.md);
    ``obs_coding`` is what the networks see of the grid: ``"onehot"`` (:func:`onehot_features`),
    ``"onehot+player"`` (that and :func:`player_features`), ``"compact"`` (:func:`compact_features`)
    or ``"scaled"`` (the observation itself); ``goal_fields`` what a ``substate`` goal holds:
    ``"cell+held+doors"`` (the player's cell, what it holds, each door's open flag) or
    ``"cell+held"`` (without the doors, which success never compares); ``goal_input`` how the
    networks see a ``substate`` goal: ``"raw"`` (its numbers), ``"onehot"`` (the cell's row and column
    one-hot, as the compact input codes the player's) or ``"onehot+raw"`` (both). ``obs_coding`` and
    ``goal_fields`` None: their default for these layouts (``spec.NAVIX_LAYOUT_DEFAULTS``).
    """
    if layouts not in NAVIX_LAYOUTS:
        raise ValueError(f"layouts must be one of {NAVIX_LAYOUTS}, got {layouts!r}")
    drawn = layouts == "random" and family(name) != "empty"
    obs_coding = obs_coding or NAVIX_LAYOUT_DEFAULTS["navix_obs"][int(drawn)]
    goal_fields = goal_fields or NAVIX_LAYOUT_DEFAULTS["navix_goal"][int(drawn and goal == "substate")]
    if drawn and obs_coding == "compact":
        raise ValueError("obs_coding 'compact' leaves the walls out, so it codes one fixed map; with "
                         "layouts='random' use 'onehot', 'onehot+player' or 'scaled'")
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
    decode = _decoder(b, drawn)
    init_ts, init_obs = b.init_ts, b.init_obs

    def fixed_reset(key):
        del key  # one fixed layout and start (docs/navix.md)
        return NavixState(jax.tree.map(jnp.asarray, init_ts), jnp.asarray(init_obs))

    reset = draws.make_reset(b) if drawn else fixed_reset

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

    if drawn:   # the evaluation goal of each episode, read from its start; eval_goals: that of this draw
        view = draws.solved_view(b)

        def episode_goal(state):
            return goal_of(view(state.obs))

        solved = np.asarray(jax.jit(goal_of)(jax.jit(view)(init_obs)), np.float32)
    else:
        episode_goal = None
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
        notes=(f"{navix_id(name)}, " + (
            "a new layout every episode; the evaluation goal is each episode's own, on layouts drawn "
            "from evaluation keys" if drawn else
            f"one fixed layout (layout_seed={layout_seed}); one evaluation goal: easy and hard are the "
            f"same set; scripted solution {len(b.plan)} actions") + "; episodes end at the time limit only"),
        episode_goal=episode_goal,
        reachable=draws.reachable(b, (lambda g: g) if goal == "substate" else decode) if drawn else None,
        layout_of=draws.layout_of(b) if drawn else None,
    )


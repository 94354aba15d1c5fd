"""``make_navix``: a Navix task as a :class:`~ucgr.envs.base.Task`, on one fixed draw or on a new
draw every episode.

Assembles the goal spaces (substate, full), success, distance, the evaluation goal (the scripted
solution's on a fixed draw, ``Task.episode_goal`` where layouts are drawn) and the network input
coding on top of :mod:`ucgr.envs.navix.build` and :mod:`ucgr.envs.navix.draws`. The rules are
described in docs/navix.md.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Callable, NamedTuple, Optional

import jax
import jax.numpy as jnp
import numpy as np

from ucgr.envs.base import Task
from ucgr.envs.navix import draws
from ucgr.envs.navix.build import BuiltTask, build_task
from ucgr.envs.navix.dynamics import NavixState
from ucgr.envs.navix.features import (OBS_CODINGS, CellsCoding, ViewCoding, cell_codes, cell_onehot_goal,
                                      cells_coding, compact_features, onehot_features, player_features,
                                      substate_decoder)
from ucgr.envs.navix.registry import (CHANNEL_MAX, GOAL_SPACES, NAVIX_GOAL_INPUTS, NAVIX_GOALS, NAVIX_LAYOUTS,
                                      NUM_ACTIONS, Substate, default_episode_length, family, lookup, navix_id)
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
    ``"onehot+player"`` (that and :func:`player_features`), ``"cells"`` (one-hot over the values
    the task's cells can take, :func:`cells_coding_of`), ``"view"`` (the first-person view,
    :class:`~ucgr.envs.navix.features.ViewCoding`, beside the player's cell, direction, what it
    holds and the doors it has opened), ``"cells+view"`` (both maps), ``"compact"`` (:func:`compact_features`)
    or ``"scaled"`` (the observation itself); ``goal_fields`` what a ``substate`` goal holds:
    ``"cell+held+doors"`` (the player's cell, what it holds, each door's open flag) or
    ``"cell+held"`` (without the doors, which success never compares); ``goal_input`` how the
    networks see a ``substate`` goal: ``"raw"`` (its numbers), ``"onehot"`` (the cell's row and column
    one-hot, as the compact input codes the player's) or ``"onehot+raw"`` (both). ``obs_coding`` and
    ``goal_fields`` None: their default for these layouts (``spec.NAVIX_LAYOUT_DEFAULTS``).
    """
    drawn, obs_coding, goal_fields, episode_length = _resolve_options(
        name, goal, layouts, obs_coding, goal_fields, goal_input, episode_length)
    built = build_task(name, int(layout_seed))
    H, W = built.H, built.W
    decode = substate_decoder(built, drawn)
    space = _substate_space(built, decode, goal_fields) if goal == "substate" else _full_space(built, decode)
    episode_goal, solved = _evaluation_goal(built, space.goal_of, drawn)
    eval_set = solved[None].astype(np.float32)
    features = _obs_features(built, obs_coding, name, int(layout_seed), drawn, decode)
    return Task(
        name=name,
        goal_space=goal,
        obs_dim=H * W * 3,
        goal_dim=space.goal_dim,
        action_dim=NUM_ACTIONS,
        discrete=True,
        episode_length=episode_length,
        reset=draws.make_reset(built) if drawn else _fixed_reset(built),
        step=built.step,
        goal_of=space.goal_of,
        success=space.success,
        distance=space.distance,
        goal_xy=space.goal_xy,
        eval_goals={"easy": eval_set, "hard": eval_set},
        full_distance=space.full_distance,
        layout=built.layout,
        cell_size=1.0,
        start_xy=np.asarray(built.start, np.float32),
        xy_to_goal=space.xy_to_goal,
        obs_features=features,
        goal_features=features if goal == "full" else (
            None if goal_input == "raw" else cell_onehot_goal(H, W, keep_raw=goal_input == "onehot+raw")),
        obs_levels=np.tile(CHANNEL_MAX, H * W),
        goal_levels=np.tile(CHANNEL_MAX, H * W) if goal == "full" else None,
        notes=_notes(name, built, drawn, layout_seed),
        episode_goal=episode_goal,
        reachable=draws.reachable(built, (lambda g: g) if goal == "substate" else decode) if drawn else None,
        layout_of=draws.layout_of(built) if drawn else None,
    )


def _resolve_options(name, goal, layouts, obs_coding, goal_fields, goal_input, episode_length) -> tuple:
    """Checks :func:`make_navix`'s options and fills in their defaults: (whether layouts are drawn,
    obs_coding, goal_fields, episode_length)."""
    if layouts not in NAVIX_LAYOUTS:
        raise ValueError(f"layouts must be one of {NAVIX_LAYOUTS}, got {layouts!r}")
    drawn = layouts == "random" and family(name) != "empty"
    obs_coding = obs_coding or NAVIX_LAYOUT_DEFAULTS["navix_obs"][int(drawn)]
    goal_fields = goal_fields or NAVIX_LAYOUT_DEFAULTS["navix_goal"][int(drawn and goal == "substate")]
    if drawn and obs_coding == "compact":
        raise ValueError("obs_coding 'compact' leaves the walls out, so it codes one fixed map; with "
                         "layouts='random' use one of " + ", ".join(repr(o) for o in OBS_CODINGS if o != "compact"))
    if obs_coding not in OBS_CODINGS:
        raise ValueError(f"obs_coding must be one of {OBS_CODINGS}, got {obs_coding!r}")
    if goal not in GOAL_SPACES:
        raise ValueError(f"Navix goal space must be one of {GOAL_SPACES}, got {goal!r}")
    if goal_fields not in NAVIX_GOALS:
        raise ValueError(f"goal_fields must be one of {NAVIX_GOALS}, got {goal_fields!r}")
    if goal_input not in NAVIX_GOAL_INPUTS:
        raise ValueError(f"goal_input must be one of {NAVIX_GOAL_INPUTS}, got {goal_input!r}")
    lookup(name)
    if episode_length is None:
        episode_length = default_episode_length(name)
    episode_length = int(episode_length)
    if episode_length <= 0:
        raise ValueError(f"episode_length must be positive, got {episode_length}")
    return drawn, obs_coding, goal_fields, episode_length


def _fixed_reset(built: BuiltTask):
    """reset(key) -> the draw's initial state, whatever the key (one fixed layout and start, docs/navix.md)."""
    init_ts, init_obs = built.init_ts, built.init_obs

    def reset(key):
        del key
        return NavixState(jax.tree.map(jnp.asarray, init_ts), jnp.asarray(init_obs))

    return reset


def _success_rule(a, g):
    """Success between two substate vectors: the goal holds the ball and so does ``a``, or ``a`` is on
    the goal's cell, holding the key where the goal does."""
    same_cell = jnp.all(jnp.round(a[..., Substate.CELL]) == jnp.round(g[..., Substate.CELL]), axis=-1)
    g_key, g_ball = g[..., Substate.KEY] > 0.5, g[..., Substate.BALL] > 0.5
    a_key, a_ball = a[..., Substate.KEY] > 0.5, a[..., Substate.BALL] > 0.5
    return jnp.where(g_ball, a_ball, same_cell & (~g_key | a_key))


def _manhattan(a, g):
    """Distance in cells between the cells of two substate vectors."""
    return jnp.sum(jnp.abs(a[..., Substate.CELL] - g[..., Substate.CELL]), axis=-1)


class _GoalSpace(NamedTuple):
    """The goal space's part of the Task (``Task`` documents each function)."""

    goal_dim: int
    goal_of: Callable
    success: Callable
    distance: Callable
    goal_xy: Callable
    xy_to_goal: Optional[Callable]
    full_distance: Optional[Callable]


def _substate_space(built: BuiltTask, decode, goal_fields: str) -> _GoalSpace:
    """Goals are decoded substates (``registry.Substate``), with or without the door flags."""
    # The door flags make every combination of open doors a goal of its own; without them a
    # goal is a cell and what is held, the two things success compares.
    goal_dim = Substate.BASE_DIM + (max(1, len(built.door_cells)) if goal_fields == "cell+held+doors" else 0)

    def goal_of(obs):
        return decode(obs)[..., :goal_dim]

    def success(obs, g):
        return _success_rule(decode(obs), g)

    def distance(obs, g):
        return _manhattan(decode(obs), g)

    def goal_xy(g):
        return jnp.asarray(g, jnp.float32)[..., Substate.CELL]

    rest = np.asarray(jax.jit(decode)(built.init_obs))[Substate.CELL.stop:goal_dim]   # the start's, after the cell

    def xy_to_goal(xy):
        xy = jnp.asarray(xy, jnp.float32)[..., :2]
        return jnp.concatenate([xy, jnp.broadcast_to(jnp.asarray(rest), xy.shape[:-1] + rest.shape)], axis=-1)

    return _GoalSpace(goal_dim, goal_of, success, distance, goal_xy, xy_to_goal=xy_to_goal, full_distance=None)


def _full_space(built: BuiltTask, decode) -> _GoalSpace:
    """Goals are whole observations; success and distance compare their decoded substates."""
    H, W = built.H, built.W

    def goal_of(obs):
        return jnp.asarray(obs, jnp.float32)

    def success(obs, g):
        return _success_rule(decode(obs), decode(g))

    def distance(obs, g):
        return _manhattan(decode(obs), decode(g))

    def goal_xy(g):
        return decode(g)[..., Substate.CELL]

    def full_distance(obs, g):
        """The number of cells whose symbol differs."""
        return jnp.sum(jnp.any(cell_codes(obs, H, W) != cell_codes(g, H, W), axis=-1), axis=-1).astype(jnp.float32)

    return _GoalSpace(H * W * 3, goal_of, success, distance, goal_xy, xy_to_goal=None, full_distance=full_distance)


def _evaluation_goal(built: BuiltTask, goal_of, drawn: bool) -> tuple:
    """(``Task.episode_goal``, the evaluation goal of the draw of ``layout_seed``). Where layouts are
    drawn, each episode's goal is read from its start (``draws.solved_view``); on one fixed draw there
    is no episode goal and the evaluation goal is that of the scripted solution's end state."""
    if not drawn:
        return None, np.asarray(jax.jit(goal_of)(built.solved_obs), np.float32)
    view = draws.solved_view(built)

    def episode_goal(state):
        return goal_of(view(state.obs))

    return episode_goal, np.asarray(jax.jit(goal_of)(jax.jit(view)(built.init_obs)), np.float32)


#: draws of Navix's reset from which the ``cells`` coding of a drawn task reads its value sets
CELLS_DRAWS = 256


@lru_cache(maxsize=None)
def cells_coding_of(name: str, layout_seed: int = 0, drawn: bool = True) -> CellsCoding:
    """The ``cells`` coding of task ``name`` (cached): derived from ``CELLS_DRAWS`` draws of its
    reset where layouts are drawn, from the one draw of ``layout_seed`` otherwise
    (``features.cells_coding`` says which rules extend the draws)."""
    built = build_task(name, int(layout_seed))
    codes = draws.sample_codes(built, CELLS_DRAWS, seed=1) if drawn else cell_codes(built.init_obs, built.H, built.W, np)
    return cells_coding(codes, built.H, built.W)


def _obs_features(built: BuiltTask, obs_coding: str, name: str, layout_seed: int, drawn: bool, decode):
    """The networks' input coding of an observation (None: the observation itself); ``decode`` the
    task's substate decoder (what the player holds, the doors it has opened)."""
    H, W = built.H, built.W
    if obs_coding == "cells":
        return cells_coding_of(name, layout_seed, drawn).encode
    if obs_coding in ("view", "cells+view"):
        cells = cells_coding_of(name, layout_seed, drawn)
        view = ViewCoding(cells)
        held_doors = slice(Substate.HELD.start, None if built.door_cells else Substate.HELD.stop)
        if obs_coding == "cells+view":
            return lambda x: jnp.concatenate([cells.encode(x), view.encode(x)], -1)
        return lambda x: jnp.concatenate([view.encode(x), player_features(x, H, W), decode(x)[..., held_doors]], -1)
    if obs_coding == "onehot":
        return lambda x: onehot_features(x, H, W)
    if obs_coding == "onehot+player":
        return lambda x: jnp.concatenate([onehot_features(x, H, W), player_features(x, H, W)], -1)
    if obs_coding == "compact":
        return lambda x: compact_features(x, built)
    return None


def _notes(name: str, built: BuiltTask, drawn: bool, layout_seed: int) -> str:
    return f"{navix_id(name)}, " + (
        "a new layout every episode; the evaluation goal is each episode's own, on layouts drawn "
        "from evaluation keys" if drawn else
        f"one fixed layout (layout_seed={layout_seed}); one evaluation goal: easy and hard are the "
        f"same set; scripted solution {len(built.plan)} actions") + "; episodes end at the time limit only"

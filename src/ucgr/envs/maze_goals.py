"""Goal spaces shared by every maze family (point mass, ant): the observation starts with x-y.

``substate`` goals are that x-y; ``full`` goals are the whole state, an evaluation goal being a rest
state (zero velocity; the ant's standing pose) moved to the goal cell's centre. Success is x-y
within a radius in both spaces; distance is the x-y distance, and ``full`` adds ``full_distance``.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np


def maze_goal_spaces(layout, goal: str, *, cell: float, rest_state, success_radius: float) -> dict:
    """The goal-related fields of a maze :class:`~ucgr.envs.base.Task`, as keyword arguments.

    ``rest_state`` (D,) is the full state whose first two entries the goal cell's x-y replaces.
    """
    rest = np.asarray(rest_state, np.float32)
    dim = rest.shape[0]

    def xy_dist(obs, g):
        return jnp.linalg.norm(obs[..., :2] - g[..., :2], axis=-1)

    def success(obs, g):
        return xy_dist(obs, g) <= success_radius

    def goal_xy(g):
        return g[..., :2]

    def centres(cells):
        return np.array([layout.cell_center(i, j, cell) for i, j in cells], np.float32)

    easy_xy, hard_xy = centres(layout.easy), centres(layout.hard)
    out = {"success": success, "distance": xy_dist, "goal_xy": goal_xy}
    if goal == "substate":
        def xy_to_goal(xy):
            return jnp.asarray(xy, jnp.float32)[..., :2]

        return {**out, "goal_dim": 2, "goal_of": lambda obs: obs[..., :2], "xy_to_goal": xy_to_goal,
                "full_distance": None, "eval_goals": {"easy": easy_xy, "hard": hard_xy}}

    rest_j = jnp.asarray(rest)

    def xy_to_goal(xy):
        xy = jnp.asarray(xy, jnp.float32)[..., :2]
        return jnp.concatenate([xy, jnp.broadcast_to(rest_j[2:], xy.shape[:-1] + (dim - 2,))], -1)

    def full_distance(obs, g):
        return jnp.linalg.norm(obs[..., :dim] - g[..., :dim], axis=-1)

    def at_rest(xy):
        states = np.repeat(rest[None], len(xy), 0)
        states[:, :2] = xy
        return states

    return {**out, "goal_dim": dim, "goal_of": lambda obs: obs[..., :dim], "xy_to_goal": xy_to_goal,
            "full_distance": full_distance, "eval_goals": {"easy": at_rest(easy_xy), "hard": at_rest(hard_xy)}}

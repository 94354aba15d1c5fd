"""A point mass in a maze layout, pure JAX: the cheap CPU stand-in for the ant.

Units: cell size 1.0, so the centre of cell (i, j) is (x, y) = (i, j). State: position p (2,) and
velocity v (2,) in cells per step. Action a in [-1, 1]^2 (clipped). One step:

    v' = clip_norm(0.9 * v + 0.05 * a, MAX_SPEED)          (MAX_SPEED = 0.2 cells/step)
    p' = p + v'  with axis-separated wall collision:

move x first: if the cell containing (x + dx + sign(dx) * r, y) is a wall (r = 0.1; outside the grid
counts as wall), x is clamped to that wall's face minus sign(dx) * r and vx is zeroed; then y moves
the same way using the updated x. |dx| <= 0.2 < 1 cell, so nothing tunnels and the point is never
inside a wall cell. At full speed a cell takes 5 steps to cross.

Observation (4,): (x, y, vx / 0.2, vy / 0.2), float32. Goal spaces: ``substate`` -> (x, y);
``full`` -> the whole observation. Success and ``distance`` use x-y Euclidean distance in both
spaces; ``full`` also gets ``full_distance`` over its 4 dims.
"""

from __future__ import annotations

from typing import NamedTuple, Optional

import jax
import jax.numpy as jnp
import numpy as np

from ucgr.envs.base import Task
from ucgr.envs.layouts import Layout
from ucgr.envs.maze_goals import maze_goal_spaces
from ucgr.envs.spec import GOAL_SPACES

MAX_SPEED = 0.2
DAMPING = 0.9
ACCEL = 0.05
MARGIN = 0.1
START_NOISE = 0.1


class PointState(NamedTuple):
    pos: jax.Array   # (2,) float32
    vel: jax.Array   # (2,) float32, cells/step
    obs: jax.Array   # (4,) float32


def default_episode_length(layout: Layout) -> int:
    """``10 * longest + 10``: twice the 5 steps/cell needed at full speed to reach the farthest
    ``G`` cell (by BFS path length), plus 10 steps of slack for accelerating."""
    return int(2 * 5 * layout.longest_goal_path() + 10)


def _observe(pos, vel):
    return jnp.concatenate([pos, vel / MAX_SPEED]).astype(jnp.float32)


def make_point_maze(
    layout: Layout,
    goal: str = "substate",
    success_radius: float = 0.25,
    episode_length: Optional[int] = None,
    name: Optional[str] = None,
) -> Task:
    """The point-mass task on ``layout``; see the module docstring for dynamics and goals.

    ``episode_length`` defaults to :func:`default_episode_length` (``10 * longest + 10`` where
    ``longest`` is ``layout.longest_goal_path()``).
    """
    if goal not in GOAL_SPACES:
        raise ValueError(f"point maze goal space must be one of {GOAL_SPACES}, got {goal!r}")
    if episode_length is None:
        episode_length = default_episode_length(layout)
    episode_length = int(episode_length)
    if episode_length <= 0:
        raise ValueError(f"episode_length must be positive, got {episode_length}")
    success_radius = float(success_radius)

    height, width = layout.height, layout.width
    walls = jnp.asarray(layout.walls)                     # (H, W) bool, captured
    si, sj = layout.start
    start_xy = np.array(layout.cell_center(si, sj, 1.0), dtype=np.float32)
    start_j = jnp.asarray(start_xy)

    def is_wall(x, y):
        i = jnp.round(x).astype(jnp.int32)
        j = jnp.round(y).astype(jnp.int32)
        inside = (i >= 0) & (i < height) & (j >= 0) & (j < width)
        w = walls[jnp.clip(i, 0, height - 1), jnp.clip(j, 0, width - 1)]
        return jnp.logical_or(~inside, w)

    def move_axis(coord, other, d, coord_is_x):
        """Move ``coord`` by ``d``; returns (new coord, hit)."""
        s = jnp.sign(d)
        new = coord + d
        probe = new + s * MARGIN
        hit = is_wall(probe, other) if coord_is_x else is_wall(other, probe)
        hit = hit & (s != 0)
        wall_cell = jnp.round(probe)
        face = wall_cell - s * 0.5
        clamped = face - s * MARGIN
        return jnp.where(hit, clamped, new), hit

    def reset(key):
        noise = jax.random.uniform(key, (2,), jnp.float32, -START_NOISE, START_NOISE)
        pos = start_j + noise
        vel = jnp.zeros((2,), jnp.float32)
        return PointState(pos=pos, vel=vel, obs=_observe(pos, vel))

    def step(state, action):
        a = jnp.clip(jnp.asarray(action, jnp.float32), -1.0, 1.0)
        v = DAMPING * state.vel + ACCEL * a
        speed = jnp.linalg.norm(v)
        v = v * jnp.minimum(1.0, MAX_SPEED / jnp.maximum(speed, 1e-12))
        x, y = state.pos[0], state.pos[1]
        nx, hit_x = move_axis(x, y, v[0], True)
        ny, hit_y = move_axis(y, nx, v[1], False)
        vel = jnp.stack([jnp.where(hit_x, 0.0, v[0]), jnp.where(hit_y, 0.0, v[1])])
        pos = jnp.stack([nx, ny]).astype(jnp.float32)
        vel = vel.astype(jnp.float32)
        return PointState(pos=pos, vel=vel, obs=_observe(pos, vel)), jnp.bool_(False)

    goals = maze_goal_spaces(layout, goal, cell=1.0, rest_state=np.zeros(4, np.float32),
                             success_radius=success_radius)
    return Task(
        name=name if name is not None else "pointmaze-" + layout.name,
        goal_space=goal,
        obs_dim=4,
        action_dim=2,
        discrete=False,
        episode_length=episode_length,
        reset=reset,
        step=step,
        **goals,
        layout=layout,
        start_xy=start_xy,
        notes=(f"point mass, max speed {MAX_SPEED} cells/step, damping {DAMPING}, "
               f"accel {ACCEL}, success radius {success_radius}"),
    )

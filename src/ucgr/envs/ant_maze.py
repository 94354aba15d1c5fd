"""The Brax ant in a maze layout (``antmaze-u``, ``antmaze-big``, ``antmaze-hardest``).

World coordinates follow :mod:`ucgr.envs.layouts` with cell size ``CELL`` = 4 m: the centre of cell
``(i, j)`` is ``(x, y) = (4 i, 4 j)``, so the pictures, the coverage count and the point mass all
share one layout module. The wall cells ``#`` become fixed boxes 2 m high that cover exactly them,
one box per straight run of walls (``wall_boxes``); free cells have none.

The model is Brax's own ``ant.xml`` (read from the installed package) with the boxes added and
collision bits set so that the torso and the four feet touch the walls, the feet touch the floor,
and the ant never collides with itself:

    floor: contype 0, conaffinity 1      feet:  contype 1, conaffinity 2
    walls: contype 2, conaffinity 0      torso: contype 0, conaffinity 2

State (29,) = q (15: torso x, y, z, quaternion w x y z, 8 joint angles) and qd (14: torso linear and
angular velocity, 8 joint velocities). The start is ``R``'s centre plus uniform noise of +-0.1 on q
and normal noise of std 0.1 on qd (as in Brax's ant). An episode lasts 1000 steps of
``dt = 0.05`` s by default and ends early when the torso height leaves ``HEALTHY_Z``
(the ant fell over or jumped); reaching a goal never ends it.

Goal spaces: ``substate`` -> the torso's x-y; ``full`` -> the whole 29-dim state. A ``full``
evaluation goal is the standing pose (Brax's ``init_q``) with zero velocity at the goal cell's
centre. Success: x-y within ``SUCCESS_RADIUS`` = 0.5 m in both spaces; ``distance`` is the x-y
distance, and ``full`` also reports ``full_distance`` over all 29 dims.

Physics pipelines (``pipeline``): ``mjx``, ``generalized``, ``positional``, ``spring``, with Brax's
own per-pipeline settings for the ant (timestep, frames per step, solver). Brax is imported only
when a task is built.
"""

from __future__ import annotations

import contextlib
import io
import warnings
import xml.etree.ElementTree as ET
from typing import Any, NamedTuple, Optional

import jax
import jax.numpy as jnp
import numpy as np

from ucgr.envs import ant_contacts
from ucgr.envs.base import Task
from ucgr.envs.layouts import Layout
from ucgr.envs.maze_goals import maze_goal_spaces
from ucgr.envs.spec import ANT_PIPELINES as PIPELINES
from ucgr.envs.spec import GOAL_SPACES

CELL = 4.0                 # metres per layout cell
WALL_HEIGHT = 2.0          # metres (box half-height 1.0)
SUCCESS_RADIUS = 0.5       # metres, x-y
HEALTHY_Z = (0.2, 1.0)     # torso height range; outside it the episode terminates
RESET_NOISE = 0.1
EPISODE_LENGTH = 1000
DT = 0.05                  # seconds per environment step, every pipeline
OBS_DIM = 29
Q_SIZE = 15
ACTION_DIM = 8
FEET = ("left_foot_geom", "right_foot_geom", "third_foot_geom", "fourth_foot_geom")


class AntState(NamedTuple):
    pipeline_state: Any    # the Brax pipeline's own state
    obs: jax.Array         # (29,) float32: q then qd


def wall_name(i: int, j: int) -> str:
    """The box whose top-left cell is ``(i, j)``."""
    return f"wall_{i}_{j}"


def wall_boxes(layout: Layout) -> list[tuple[int, int, int, int]]:
    """The wall cells as few boxes (i, j, rows, cols) that cover exactly them, without overlap.

    Greedy: from each uncovered wall cell in row-major order, the longest run of wall cells to the
    right, then as many rows down as the whole run is wall. One box per straight wall instead of
    one per cell means far fewer foot-wall contact pairs at every physics substep.
    """
    walls = np.asarray(layout.walls, bool)
    covered = np.zeros_like(walls)
    boxes = []
    for i in range(walls.shape[0]):
        for j in range(walls.shape[1]):
            if not walls[i, j] or covered[i, j]:
                continue
            w = 1
            while j + w < walls.shape[1] and walls[i, j + w] and not covered[i, j + w]:
                w += 1
            h = 1
            while i + h < walls.shape[0] and walls[i + h, j:j + w].all() and not covered[i + h, j:j + w].any():
                h += 1
            covered[i:i + h, j:j + w] = True
            boxes.append((i, j, h, w))
    return boxes


def maze_xml(layout: Layout, merge_walls: bool = True) -> str:
    """Brax's ant.xml with ``layout``'s walls as boxes: merged (``wall_boxes``), or one per wall cell
    (``merge_walls=False``, kept to measure what merging saves: benchmarks/ant_walls.py)."""
    from etils import epath

    path = epath.resource_path("brax") / "envs/assets/ant.xml"
    root = ET.fromstring(path.read_text())
    world = root.find("worldbody")
    for geom in root.iter("geom"):
        name = geom.get("name", "")
        if name == "floor":
            geom.set("contype", "0")
            geom.set("conaffinity", "1")
        elif name in FEET:
            geom.set("contype", "1")
            geom.set("conaffinity", "2")
        elif name == "torso_geom":
            geom.set("contype", "0")
            geom.set("conaffinity", "2")
    # The floor must reach past the maze (Brax's is 40 m square: too small for Hardest).
    floor = world.find("geom[@name='floor']")
    half = CELL * (max(layout.height, layout.width) + 2)
    floor.set("size", f"{half:g} {half:g} 40")
    cells = [(i, j, 1, 1) for i, j in zip(*np.nonzero(layout.walls))]
    for i, j, h, w in (wall_boxes(layout) if merge_walls else cells):
        # cell (i, j) is centred at (CELL i, CELL j): the box spans cells i..i+h-1 and j..j+w-1
        x, y = layout.cell_center(i + (h - 1) / 2, j + (w - 1) / 2, CELL)
        ET.SubElement(world, "geom", {
            "name": wall_name(i, j), "type": "box",
            "pos": f"{x:g} {y:g} {WALL_HEIGHT / 2:g}",
            "size": f"{CELL * h / 2:g} {CELL * w / 2:g} {WALL_HEIGHT / 2:g}",
            "contype": "2", "conaffinity": "0", "rgba": "0.55 0.45 0.35 1"})
    return ET.tostring(root, encoding="unicode")


def load_system(layout: Layout, pipeline: str, merge_walls: bool = True):
    """The Brax System for ``layout`` with the per-pipeline settings Brax's ant uses.

    Returns (sys, pipeline module, frames per environment step)."""
    if pipeline not in PIPELINES:
        raise ValueError(f"pipeline must be one of {PIPELINES}, got {pipeline!r}")
    import mujoco

    from ucgr.envs.deps import broken_build

    try:
        # MJX prints "Failed to import warp" on import when the optional Warp backend is absent.
        with contextlib.redirect_stdout(io.StringIO()):
            from brax.io import mjcf
        with warnings.catch_warnings():  # "Brax System ... not actively being maintained"
            warnings.filterwarnings("ignore", message="Brax System", category=UserWarning)
            sys = mjcf.loads(maze_xml(layout, merge_walls))
    except (ImportError, AttributeError, TypeError) as e:  # e.g. Brax 0.14 reading a field mujoco 4.1 dropped
        raise broken_build("antmaze", e) from None
    if pipeline in ("spring", "positional"):
        sys = sys.tree_replace({"opt.timestep": 0.005})
    if pipeline == "positional":
        sys = sys.replace(actuator=sys.actuator.replace(gear=200 * jnp.ones_like(sys.actuator.gear)))
    if pipeline == "mjx":
        sys = sys.tree_replace({
            "opt.solver": mujoco.mjtSolver.mjSOL_NEWTON,
            "opt.disableflags": mujoco.mjtDisableBit.mjDSBL_EULERDAMP,
            "opt.iterations": 1,
            "opt.ls_iterations": 4,
        })
    n_frames = int(round(DT / float(sys.opt.timestep)))
    if pipeline == "mjx":
        from brax.mjx import pipeline as pipe
    elif pipeline == "generalized":
        from brax.generalized import pipeline as pipe
    elif pipeline == "positional":
        from brax.positional import pipeline as pipe
    else:
        from brax.spring import pipeline as pipe
    return sys, pipe, n_frames


def make_ant_maze(
    layout: Layout,
    goal: str = "substate",
    episode_length: Optional[int] = None,
    pipeline: str = "spring",
    name: Optional[str] = None,
    merge_walls: bool = True,
    fast_contacts: bool = True,
) -> Task:
    """The ant task on ``layout``; see the module docstring. ``fast_contacts`` (spring only): the
    same wall contacts computed for less (``ucgr.envs.ant_contacts``); off, MJX's and Brax's own."""
    if goal not in GOAL_SPACES:
        raise ValueError(f"ant maze goal space must be one of {GOAL_SPACES}, got {goal!r}")
    episode_length = int(episode_length or EPISODE_LENGTH)
    sys, pipe, n_frames = load_system(layout, pipeline, merge_walls)
    substep = ant_contacts.stepper(sys, pipe, fast=fast_contacts and pipeline == "spring")
    init_q = jnp.asarray(sys.init_q, jnp.float32)                 # standing pose at the origin
    si, sj = layout.start
    start_xy = np.array(layout.cell_center(si, sj, CELL), np.float32)
    start_q = init_q.at[:2].set(jnp.asarray(start_xy))
    qd_size = sys.qd_size()

    def observe(ps):
        return jnp.concatenate([ps.q, ps.qd]).astype(jnp.float32)

    def reset(key):
        k1, k2 = jax.random.split(key)
        q = start_q + jax.random.uniform(k1, (Q_SIZE,), jnp.float32, -RESET_NOISE, RESET_NOISE)
        qd = RESET_NOISE * jax.random.normal(k2, (qd_size,), jnp.float32)
        ps = pipe.init(sys, q, qd)
        return AntState(ps, observe(ps))

    def step(state, action):
        a = jnp.clip(jnp.asarray(action, jnp.float32), -1.0, 1.0)

        def frame(ps, _):
            return substep(ps, a), None

        ps = jax.lax.scan(frame, state.pipeline_state, None, length=n_frames)[0]
        obs = observe(ps)
        z = obs[2]
        fell = (z < HEALTHY_Z[0]) | (z > HEALTHY_Z[1]) | ~jnp.all(jnp.isfinite(obs))
        return AntState(ps, obs), fell

    standing = np.concatenate([np.asarray(init_q), np.zeros(qd_size, np.float32)]).astype(np.float32)
    goals = maze_goal_spaces(layout, goal, cell=CELL, rest_state=standing, success_radius=SUCCESS_RADIUS)

    task = Task(
        name=name if name is not None else "antmaze-" + layout.name,
        goal_space=goal,
        obs_dim=OBS_DIM,
        action_dim=ACTION_DIM,
        discrete=False,
        episode_length=episode_length,
        reset=reset,
        step=step,
        **goals,
        layout=layout,
        cell_size=CELL,
        start_xy=start_xy,
        notes=(f"Brax ant, pipeline {pipeline}, dt {DT} s ({n_frames} frames of {float(sys.opt.timestep):g} s), "
               f"cells {CELL:g} m, success radius {SUCCESS_RADIUS} m"),
    )
    # The System, for renders (brax.io.html); not part of the protocol.
    object.__setattr__(task, "brax_sys", sys)
    return task

"""Building a Navix task's draw of ``layout_seed``, replaying actions through it, and its self-check.

:func:`build_task` resets Navix once, derives the layout and the planner's world, plans the
scripted solution, replays it through the real ``step`` and checks that it solves the task; the
result, a :class:`BuiltTask`, is cached per (name, layout_seed) and is what the other modules of
the package read. Under ``navix_layouts=fixed`` that draw is the task's one layout; under
``random`` it is one draw among many (``ucgr.envs.navix.draws``). See docs/navix.md.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Any, Optional

import jax
import jax.numpy as jnp
import numpy as np

from ucgr.envs.navix.dynamics import (NavixState, fix_initial, import_navix, make_step, observe, positions,
                                      symbol_grid)
from ucgr.envs.navix.features import substate_decoder
from ucgr.envs.navix.planner import PlannerWorld, plan_solution
from ucgr.envs.navix.registry import DONE, TAG_WALL, Substate, navix_id
from ucgr.envs.navix.registry import family as navix_family


@dataclass(frozen=True)
class BuiltTask:
    """A Navix task built on its draw of ``layout_seed`` (:func:`build_task`).

    - ``env``: the Navix environment (no observation function: ``dynamics.observe`` makes ours);
    - ``step``: the patched step, jitted, ``(NavixState, action) -> (NavixState, False)``;
    - ``init_ts``, ``init_obs``: the draw's initial Timestep (numpy pytree, after
      ``dynamics.fix_initial``) and its observation ``(H * W * 3,)``;
    - ``H``, ``W``: the grid's height and width in cells;
    - ``family``: ``"empty"``, ``"fourrooms"``, ``"doorkey"`` or ``"keycorridor"``;
    - ``door_cells``: the (row, col) of each door, sorted (the fixed draw's door flags follow it);
    - ``has_key``, ``has_ball``: whether the task has a key, a ball;
    - ``goal_cell``: the goal tile's (row, col), None where there is none (KeyCorridor);
    - ``start``, ``start_dir``: the player's start cell and direction (an index into ``DIRS``);
    - ``layout``: the draw as a ``ucgr.envs.layouts.Layout`` (:func:`grid_layout`);
    - ``plan``: the scripted solution's actions; ``solved_obs`` the observation after them, whose
      goal is the fixed draw's evaluation goal;
    - ``replay``: compiled ``(REPLAY_CHUNK * k,)`` actions -> per-step (obs, terminated, t) from
      the initial state;
    - ``draw``: key -> (Timestep after ``fix_initial``, symbolic grid, obs), Navix's reset,
      traceable (``draws.make_reset`` draws a new layout with it);
    - ``ball_name``, ``goal_name``: the entity names of the ball (KeyCorridor) and of the goal
      tile, None where the task has none;
    - ``draw_once``: ``draw`` compiled for one key, on the host (``draws.sample_codes`` calls it
      for many keys without compiling again).
    """

    env: Any
    step: Any
    init_ts: Any
    init_obs: np.ndarray
    H: int
    W: int
    family: str
    door_cells: tuple
    has_key: bool
    has_ball: bool
    goal_cell: Optional[tuple]
    start: tuple
    start_dir: int
    layout: Any
    plan: tuple
    solved_obs: np.ndarray
    replay: Any
    draw: Any
    ball_name: Optional[str]
    goal_name: Optional[str]
    draw_once: Any = None


REPLAY_CHUNK = 128
# One-off computations (the layout's reset, scripted replays) are compiled with XLA's cheapest
# settings: each runs once, so optimising it costs more than it saves.
_QUICK = {"xla_backend_optimization_level": 0, "xla_llvm_disable_expensive_passes": True}


def compile_once(fn, *args):
    """``fn`` compiled for ``args`` with XLA's cheapest settings, for a computation that runs once."""
    return jax.jit(fn).lower(*args).compile(compiler_options=_QUICK)


def _make_replay(step, init_ts, init_obs):
    def run(acts):
        st0 = NavixState(jax.tree.map(jnp.asarray, init_ts), jnp.asarray(init_obs))

        def body(st, a):
            st2, term = step(st, a)
            return st2, (st2.obs, term, st2.timestep.t)

        return jax.lax.scan(body, st0, acts)[1]

    compiled = {}

    def replay(acts):
        n = acts.shape[0]
        if n not in compiled:
            compiled[n] = compile_once(run, acts)
        return compiled[n](acts)

    return replay


def _run_replay(fn, actions):
    n = len(actions)
    if n == 0:
        raise ValueError("replay needs at least one action")
    padded = np.full(-(-n // REPLAY_CHUNK) * REPLAY_CHUNK, DONE, np.int32)
    padded[:n] = np.asarray(actions, np.int32)
    obs, term, t = jax.device_get(fn(jnp.asarray(padded)))
    return obs[:n], term[:n], t[:n]


def _cell(entity) -> tuple:
    """The (row, col) of an entity's first instance."""
    return tuple(int(v) for v in positions(entity)[0])


def _first(x) -> int:
    return int(np.asarray(x).reshape(-1)[0])


def planner_world(ts, sym, ball_name, goal_name) -> PlannerWorld:
    """The planner's copy of one draw: a numpy Timestep (after ``fix_initial``) and its symbolic grid."""
    ents = ts.state.entities
    doors = {}
    if "door" in ents:
        d = ents["door"]
        for p, req, op in zip(positions(d), np.asarray(d.requires).reshape(-1),
                              np.asarray(d.open).reshape(-1)):
            doors[(int(p[0]), int(p[1]))] = [bool(req != -1), bool(op == 1), int(req)]
    has_key = "key" in ents
    player = ents["player"]
    return PlannerWorld(
        wall=np.asarray(sym)[..., 0] == TAG_WALL, doors=doors,
        key=_cell(ents["key"]) if has_key else None,
        key_id=_first(ents["key"].id) if has_key else -2,
        ball=_cell(ents[ball_name]) if ball_name else None,
        goal=_cell(ents[goal_name]) if goal_name else None,
        pos=_cell(player), dir=_first(player.direction))


def grid_layout(name: str, wall, start: tuple):
    """The Layout of one draw: '#' its walls (``wall`` (H, W) bool), 'R' the start, 'G' the cells
    reachable from it (doors open), '.' the others."""
    from ucgr.envs.layouts import Layout, bfs_distances

    H, W = wall.shape
    seen = bfs_distances(wall, start) >= 0
    rows = ["".join("#" if wall[r, c] else "R" if (r, c) == start else "G" if seen[r, c] else "." for c in range(W))
            for r in range(H)]
    return Layout(name=name, grid=tuple(rows))


def _navix_reset(env, H: int, W: int):
    """key -> (Navix's reset of ``env`` after ``fix_initial``, its symbolic grid, its obs), traceable."""
    from navix.rendering.cache import RenderingCache

    tiny_cache = RenderingCache(patches=jnp.zeros((1, 1, 1, 3), jnp.uint8))  # we never render RGB

    def initial(k):
        ts = fix_initial(env.reset(k, tiny_cache))
        return ts, symbol_grid(ts.state, H, W), observe(ts.state, H, W)

    return initial


def _object_names(ents) -> tuple:
    """The entity names of the ball and of the goal tile among a state's entities (None if absent)."""
    from navix.entities import Ball, Goal

    ball_name = next((k for k, e in ents.items() if isinstance(e, Ball)), None)
    goal_name = next((k for k, e in ents.items() if isinstance(e, Goal)), None)
    return ball_name, goal_name


def _start_and_goal(name: str, layout_seed: int, ents, goal_name) -> tuple:
    """The player's start cell and direction and the goal tile's cell (None if there is none);
    refuses a draw whose start is its goal."""
    player = ents["player"]
    start, start_dir = _cell(player), _first(player.direction)
    goal_cell = _cell(ents[goal_name]) if goal_name else None
    if goal_cell is not None and goal_cell == start:
        raise ValueError(f"{name} with layout_seed={layout_seed}: start and goal coincide; "
                         "use another layout_seed")
    return start, start_dir, goal_cell


def _check_solution(name: str, built: BuiltTask, world: PlannerWorld) -> None:
    """The replayed script must solve the task in the real dynamics, and end where the planner did."""
    sub = np.asarray(jax.jit(substate_decoder(built))(built.solved_obs))
    cell = tuple(sub[Substate.CELL].astype(int))
    ok = sub[Substate.BALL] == 1.0 if built.family == "keycorridor" else cell == built.goal_cell
    if not ok or (world.pos != cell):
        raise RuntimeError(f"{name}: the scripted solution does not solve the task "
                           f"(achieved {sub.tolist()}, planner pose {world.pos})")


@lru_cache(maxsize=None)
def build_task(name: str, layout_seed: int) -> BuiltTask:
    """The task ``name`` built on Navix's draw of ``PRNGKey(layout_seed)``, its scripted solution
    checked in the real dynamics (cached)."""
    nx = import_navix()
    env = nx.make(navix_id(name), observation_fn=nx.observations.none)
    H, W = int(env.height), int(env.width)
    draw = _navix_reset(env, H, W)
    key0 = jax.random.PRNGKey(int(layout_seed))
    draw_once = compile_once(draw, key0)
    init_ts, sym, init_obs = jax.device_get(draw_once(key0))
    ents = init_ts.state.entities
    ball_name, goal_name = _object_names(ents)
    has_key = "key" in ents
    start, start_dir, goal_cell = _start_and_goal(name, layout_seed, ents, goal_name)

    world = planner_world(init_ts, sym, ball_name, goal_name)
    door_cells = tuple(sorted(world.doors))
    layout = grid_layout(f"{name}-seed{layout_seed}", world.wall, start)
    family = navix_family(name)
    plan = plan_solution(world, family)

    # jit-wrapped, the step is traced once per task and shape: the loop's prefill, training and
    # evaluation rollouts reuse that trace instead of re-running Navix's Python each time.
    step = jax.jit(make_step(env, init_ts, H, W, ball_name, has_key))
    replay_fn = _make_replay(step, init_ts, init_obs)
    solved_obs = _run_replay(replay_fn, plan)[0][-1]
    built = BuiltTask(env=env, step=step, init_ts=init_ts, init_obs=init_obs, H=H, W=W, family=family,
                      door_cells=door_cells, has_key=has_key, has_ball=ball_name is not None,
                      goal_cell=goal_cell, start=start, start_dir=start_dir, layout=layout,
                      plan=tuple(plan), solved_obs=solved_obs, replay=replay_fn, draw=draw,
                      ball_name=ball_name, goal_name=goal_name, draw_once=draw_once)
    _check_solution(name, built, world)
    return built


def solution(name: str, layout_seed: int = 0) -> list:
    """The scripted action sequence whose end state defines the evaluation goal."""
    return list(build_task(name, int(layout_seed)).plan)


def replay(name: str, actions, layout_seed: int = 0):
    """Run ``actions`` from the task's reset state through its ``step`` (one compiled scan per
    task, padded with no-ops to a multiple of 128). Returns numpy arrays, one row per action:
    obs after the action ``(n, obs_dim)``, terminated ``(n,)``, Navix's step counter ``(n,)``."""
    return _run_replay(build_task(name, int(layout_seed)).replay, list(actions))

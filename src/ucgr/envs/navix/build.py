"""Building a Navix task's draw of ``layout_seed``, replaying actions through it, and its self-check.

``_build`` resets Navix once, derives the layout and the planner's world, plans the scripted
solution, replays it through the real ``step`` and checks that it solves the task; the result is
cached per (name, layout_seed). Under ``navix_layouts=fixed`` that draw is the task's one layout;
under ``random`` it is one draw among many (``ucgr.envs.navix.draws``). See docs/navix.md.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Any, Optional

import jax
import jax.numpy as jnp
import numpy as np

from ucgr.envs.navix.dynamics import (NavixState, _fix_initial, _import_navix, _make_step, _observe,
                                      _positions, _symbol_grid)
from ucgr.envs.navix.features import _decoder
from ucgr.envs.navix.planner import _World, _plan
from ucgr.envs.navix.registry import DIRS, DONE, TAG_WALL, navix_id
from ucgr.envs.navix.registry import family as navix_family


@dataclass(frozen=True)
class _Built:
    env: Any
    step: Any
    init_ts: Any                  # numpy pytree of the fixed initial navix Timestep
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
    replay: Any                   # compiled (REPLAY_CHUNK * k,) actions -> per-step (obs, terminated, t)
    draw: Any                     # key -> (navix Timestep after _fix_initial, symbolic grid, obs), traceable
    ball_name: Optional[str]      # the ball's entity name (KeyCorridor), else None
    goal_name: Optional[str]      # the goal tile's entity name, else None


REPLAY_CHUNK = 128
# One-off computations (the layout's reset, scripted replays) are compiled with XLA's cheapest
# settings: XLA:CPU needs seconds to optimise Navix's KeyCorridor reset, which runs once.
_QUICK = {"xla_backend_optimization_level": 0, "xla_llvm_disable_expensive_passes": True}


def _compile_once(fn, *args):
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
            compiled[n] = _compile_once(run, acts)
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


def _world_of(ts, sym, ball_name, goal_name) -> _World:
    """The planner's copy of one draw: a numpy Timestep (after ``_fix_initial``) and its symbolic grid."""
    ents = ts.state.entities
    doors = {}
    if "door" in ents:
        d = ents["door"]
        for p, req, op in zip(_positions(d), np.asarray(d.requires).reshape(-1),
                              np.asarray(d.open).reshape(-1)):
            doors[(int(p[0]), int(p[1]))] = [bool(req != -1), bool(op == 1), int(req)]
    has_key = "key" in ents
    player = ents["player"]
    return _World(
        wall=np.asarray(sym)[..., 0] == TAG_WALL, doors=doors,
        key=tuple(int(v) for v in _positions(ents["key"])[0]) if has_key else None,
        key_id=int(np.asarray(ents["key"].id).reshape(-1)[0]) if has_key else -2,
        ball=tuple(int(v) for v in _positions(ents[ball_name])[0]) if ball_name else None,
        goal=tuple(int(v) for v in _positions(ents[goal_name])[0]) if goal_name else None,
        pos=tuple(int(v) for v in _positions(player)[0]),
        dir=int(np.asarray(player.direction).reshape(-1)[0]))


def grid_layout(name: str, wall, start: tuple):
    """The Layout of one draw: '#' its walls (``wall`` (H, W) bool), 'R' the start, 'G' the cells
    reachable from it (doors open), '.' the others."""
    from ucgr.envs.layouts import Layout

    H, W = wall.shape
    seen = np.zeros((H, W), bool)
    seen[start] = True
    queue = [start]
    while queue:
        r, c = queue.pop()
        for dr, dc in DIRS:
            n = (r + dr, c + dc)
            if 0 <= n[0] < H and 0 <= n[1] < W and not wall[n] and not seen[n]:
                seen[n] = True
                queue.append(n)
    rows = ["".join("#" if wall[r, c] else "R" if (r, c) == start else "G" if seen[r, c] else "." for c in range(W))
            for r in range(H)]
    return Layout(name=name, grid=tuple(rows))


@lru_cache(maxsize=None)
def _build(name: str, layout_seed: int) -> _Built:
    nx = _import_navix()
    from navix.entities import Ball, Goal
    from navix.rendering.cache import RenderingCache

    env = nx.make(navix_id(name), observation_fn=nx.observations.none)
    tiny_cache = RenderingCache(patches=jnp.zeros((1, 1, 1, 3), jnp.uint8))  # we never render RGB
    H, W = int(env.height), int(env.width)

    def initial(k):
        ts = _fix_initial(env.reset(k, tiny_cache))
        return ts, _symbol_grid(ts.state, H, W), _observe(ts.state, H, W)

    key0 = jax.random.PRNGKey(int(layout_seed))
    init_ts, sym, init_obs = jax.device_get(_compile_once(initial, key0)(key0))
    s = init_ts.state
    ents = s.entities
    ball_name = next((k for k, e in ents.items() if isinstance(e, Ball)), None)
    goal_name = next((k for k, e in ents.items() if isinstance(e, Goal)), None)
    has_key = "key" in ents
    step = _make_step(env, init_ts, H, W, ball_name, has_key)

    player = ents["player"]
    start = tuple(int(v) for v in _positions(player)[0])
    start_dir = int(np.asarray(player.direction).reshape(-1)[0])
    goal_cell = tuple(int(v) for v in _positions(ents[goal_name])[0]) if goal_name else None
    if goal_cell is not None and goal_cell == start:
        raise ValueError(f"{name} with layout_seed={layout_seed}: start and goal coincide; "
                         "use another layout_seed")

    world = _world_of(init_ts, sym, ball_name, goal_name)
    wall, door_cells = world.wall, tuple(sorted(world.doors))

    layout = grid_layout(f"{name}-seed{layout_seed}", wall, start)

    family = navix_family(name)
    plan = _plan(world, family)

    # jit-wrapped, the step is traced once per task and shape: the loop's prefill, training and
    # evaluation rollouts reuse that trace instead of re-running Navix's Python each time.
    step = jax.jit(step)
    replay_fn = _make_replay(step, init_ts, init_obs)
    solved_obs = _run_replay(replay_fn, plan)[0][-1]
    built = _Built(env=env, step=step, init_ts=init_ts, init_obs=init_obs, H=H, W=W, family=family,
                   door_cells=door_cells, has_key=has_key, has_ball=ball_name is not None,
                   goal_cell=goal_cell, start=start, start_dir=start_dir, layout=layout,
                   plan=tuple(plan), solved_obs=solved_obs, replay=replay_fn, draw=initial,
                   ball_name=ball_name, goal_name=goal_name)
    # the replayed script must solve the task in the real dynamics
    sub = np.asarray(jax.jit(_decoder(built))(solved_obs))
    ok = sub[4] == 1.0 if family == "keycorridor" else tuple(sub[:2].astype(int)) == goal_cell
    if not ok or (world.pos != tuple(sub[:2].astype(int))):
        raise RuntimeError(f"{name}: the scripted solution does not solve the task "
                           f"(achieved {sub.tolist()}, planner pose {world.pos})")
    return built


def solution(name: str, layout_seed: int = 0) -> list:
    """The scripted action sequence whose end state defines the evaluation goal."""
    return list(_build(name, int(layout_seed)).plan)


def replay(name: str, actions, layout_seed: int = 0):
    """Run ``actions`` from the task's reset state through its ``step`` (one compiled scan per
    task, padded with no-ops to a multiple of 128). Returns numpy arrays, one row per action:
    obs after the action ``(n, obs_dim)``, terminated ``(n,)``, Navix's step counter ``(n,)``."""
    return _run_replay(_build(name, int(layout_seed)).replay, list(actions))


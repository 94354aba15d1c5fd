"""Navix gridworlds (MiniGrid in JAX) as :class:`~ucgr.envs.base.Task` objects.

Tasks and episode lengths
-------------------------
Each name maps to a Navix environment id. The time limit (``Task.episode_length``; Navix's own
``max_steps`` is ignored, see *Termination*) follows MiniGrid's defaults:

=============================== ================================ ==============================
ucgr name                       Navix id                         episode length (MiniGrid rule)
=============================== ================================ ==============================
``navix-empty`` (= ``-8x8``)     ``Navix-Empty-8x8-v0``           ``4 * size**2`` = 256
``navix-empty-{5,6,16}x..``     ``Navix-Empty-NxN-v0``           100, 144, 1024
``navix-fourrooms``             ``Navix-FourRooms-v0`` (19x19)   100 (MiniGrid's fixed value)
``navix-doorkey`` (= ``-8x8``)   ``Navix-DoorKey-8x8-v0``         ``10 * size**2`` = 640
``navix-doorkey-{5,6,16}x..``   ``Navix-DoorKey-NxN-v0``         250, 360, 2560
``navix-keycorridor-sXrY``      ``Navix-KeyCorridorSXRY-v0``     ``30 * room_size**2`` (S3: 270,
                                (S3R1, S3R2, S3R3, S4R3, S5R3,   S4: 480, S5: 750, S6: 1080)
                                S6R3)
=============================== ================================ ==============================

Navix's ``*-Random-*`` variants, and its other families, are not wrapped.

One fixed layout per task
-------------------------
Navix (like MiniGrid) draws FourRooms' openings, start and goal, DoorKey's wall/door/key, and
KeyCorridor's rooms, key, ball and start at every reset. Here the layout is drawn **once**, with
``jax.random.PRNGKey(layout_seed)`` (default 0), when the task is built; ``reset(key)`` ignores its
key and always returns that state. So a single evaluation goal is meaningful, and
``Task.layout`` / ``start_xy`` describe the one map.

Actions
-------
Discrete, ``action_dim = 7``, MiniGrid's set (Navix's default): 0 turn left (counter-clockwise),
1 turn right (clockwise), 2 forward, 3 pick up, 4 drop, 5 toggle (open a door; a locked door
needs the matching key in hand; doors never close again, as in Navix), 6 done (no-op). Directions
are 0 east (column + 1), 1 south (row + 1), 2 west, 3 north.

The player holds one object at a time, as in MiniGrid. Departures from Navix 0.7.4, which
in these cases does not follow MiniGrid (see :func:`_make_step` and :func:`_fix_initial`):

* *pick up* with a full hand does nothing (Navix would overwrite the pocket and lose the first
  key), and picks up KeyCorridor's ball too (Navix's ``pickup`` only knows keys, so its
  KeyCorridor cannot be solved);
* *drop* is ours: it puts the held key or ball on the cell in front if that cell is empty floor
  (no wall, door, goal or object) and empties the hand (Navix's ``drop`` never empties the pocket);
* KeyCorridor's doors sit on cells that Navix's base grid keeps as wall (-1), so no door can ever
  be passed, open or not; the base grid is cleared under every door at reset (Navix's DoorKey does
  the same for its door);
* KeyCorridor's locked door is created by Navix with ``open=2`` (symbolic state 254, and it would
  count as walkable); it is reset to closed-and-locked, so the key is needed, as in MiniGrid.

Termination
-----------
Episodes end at the time limit only: ``step`` returns ``terminated=False`` always. Navix's
``Environment.step`` auto-resets when the previous timestep was terminal (goal reached) or
truncated (``max_steps``); we never call it. ``step`` calls the underlying transition
``Environment._step`` (transition + reward + step type, no reset), then sets ``step_type`` back to
0 (transition) and clears Navix's event flags before each step, so reaching the goal or picking
up the ball never ends or resets anything: the player can stand on the goal, leave and return.

Observation (``obs_dim = H * W * 3``)
-------------------------------------
The fully observable symbolic grid (Navix ``observations.symbolic``: per cell entity tag, colour,
state), row-major ``(H, W, 3)`` flattened, float32, each channel divided by its largest value:
tag / 10 (1 floor, 2 wall, 4 door, 5 key, 6 ball, 8 goal, 10 player), colour / 5, state / 3
(player: its direction 0-3; door: 0 open, 1 closed, 2 locked). Two fixes so that the grid alone
determines the goal: the player is drawn on top (Navix draws goal and door tiles over it), and
the corner cell ``(0, W-1)``, where Navix parks carried objects, is drawn as the wall it is.
A held object is not drawn: it is recognised by its absence (each task has at most one key and
one ball, and nothing else removes them).

Goal spaces
-----------
``substate`` (``goal_dim = 5 + n_doors``, ``n_doors >= 1``)::

    [row, col,                 player cell (raw grid coordinates, as floats)
     nothing, key, ball,       what the player holds, one-hot
     door_1 .. door_n]         1.0 if the door is open else 0.0, doors in row-major order of
                               their cells (KeyCorridor's doubled door entities count once);
                               a single 0.0 when the task has no door

``full`` (``goal_dim = obs_dim``): the whole observation, ``goal_of(obs) = obs``.

``goal_of`` decodes everything from the observation vector alone: the player is the cell whose tag
is the player's, held objects are the missing ones, door cells are at fixed positions (open: state
0, or the player stands in the doorway, as closed doors cannot be entered).

Success, distance, evaluation goals
-----------------------------------
``success(obs, goal)``, the same rule in both spaces (a ``full`` goal is decoded first):

* a goal that holds the ball (KeyCorridor's own condition) is achieved by holding the ball,
  wherever the player is;
* any other goal needs the player on the goal's cell and, if the goal holds the key, the key in
  hand. Doors and direction are not compared.

``distance``: Manhattan distance in cells between the player and the goal's cell. ``full`` goals
also get ``full_distance``: the number of grid cells whose symbol differs.

Evaluation goal (one per task; ``eval_goals["easy"]`` and ``["hard"]`` are the same 1-goal set):
the goal representation of the state where a shortest-path script (computed here by Dijkstra over
cells and directions, leg by leg, and replayed through ``step`` when the task is built) first
solves the task: Empty/FourRooms: the player on the goal tile; DoorKey: key fetched, door opened,
player on the goal tile holding the key; KeyCorridor: key fetched, locked door opened, key dropped
next to the player, ball picked up (the player next to where the ball was, doors opened on the
way open).

``layout``: a :class:`~ucgr.envs.layouts.Layout` of the fixed map with cell size 1: ``#`` wall
(border and interior walls), ``R`` the start, ``G`` every other cell the player can reach (doors and
object cells included), ``.`` any unreachable cell. ``goal_xy(goal)`` is the goal's (row, col).
"""

from __future__ import annotations

import heapq
import re
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any, NamedTuple, Optional

import jax
import jax.numpy as jnp
import numpy as np

from ucgr.envs.base import Task

GOAL_SPACES = ("substate", "full")

# MiniGrid action set (Navix's DEFAULT_ACTION_SET)
LEFT, RIGHT, FORWARD, PICKUP, DROP, TOGGLE, DONE = range(7)
ACTION_NAMES = ("left", "right", "forward", "pickup", "drop", "toggle", "done")
NUM_ACTIONS = 7
DIRS = ((0, 1), (1, 0), (0, -1), (-1, 0))        # east, south, west, north as (d_row, d_col)

# Navix symbolic ids and the scale of each observation channel
TAG_FLOOR, TAG_WALL, TAG_DOOR, TAG_KEY, TAG_BALL, TAG_GOAL, TAG_PLAYER = 1, 2, 4, 5, 6, 8, 10
WALL_COLOUR = 5
CHANNEL_MAX = np.array([10.0, 5.0, 3.0], np.float32)   # tag, colour, state
EMPTY_POCKET = -1
BALL_POCKET = 100                                       # our pocket id for a held ball

# --------------------------------------------------------------------------------------- names
# ucgr name -> (navix id, episode length, description)
_SPECS: dict = {}
for _n in (5, 6, 8, 16):
    _SPECS[f"navix-empty-{_n}x{_n}"] = (f"Navix-Empty-{_n}x{_n}-v0", 4 * _n * _n,
                                        f"Navix empty {_n}x{_n} room: reach the goal tile")
    _SPECS[f"navix-doorkey-{_n}x{_n}"] = (f"Navix-DoorKey-{_n}x{_n}-v0", 10 * _n * _n,
                                          f"Navix DoorKey {_n}x{_n}: key, door, goal tile")
_SPECS["navix-empty"] = _SPECS["navix-empty-8x8"]
_SPECS["navix-doorkey"] = _SPECS["navix-doorkey-8x8"]
_SPECS["navix-fourrooms"] = ("Navix-FourRooms-v0", 100, "Navix FourRooms 19x19: reach the goal tile")
for _s, _r in ((3, 1), (3, 2), (3, 3), (4, 3), (5, 3), (6, 3)):
    _SPECS[f"navix-keycorridor-s{_s}r{_r}"] = (
        f"Navix-KeyCorridorS{_s}R{_r}-v0", 30 * _s * _s,
        f"Navix KeyCorridor S{_s}R{_r}: fetch the key, unlock the door, pick up the ball")

#: the five headline tasks (registered in ``ucgr.envs.TASKS``)
MAIN_TASKS = ("navix-empty", "navix-fourrooms", "navix-doorkey", "navix-keycorridor-s3r2",
              "navix-keycorridor-s3r3")


def known(name: str) -> bool:
    """Whether ``name`` is a Navix task this module builds (does not import Navix)."""
    return name in _SPECS


def names() -> list:
    """Every Navix task name, including sizes and aliases."""
    return list(_SPECS)


def navix_id(name: str) -> str:
    return _spec(name)[0]


def default_episode_length(name: str) -> int:
    return int(_spec(name)[1])


def description(name: str) -> str:
    return _spec(name)[2]


def _spec(name):
    if name not in _SPECS:
        raise ValueError(f"unknown Navix task {name!r}; known: {', '.join(_SPECS)}")
    return _SPECS[name]


# --------------------------------------------------------------------------------------- state
class NavixState(NamedTuple):
    timestep: Any    # navix.Timestep (its .state is navix's State)
    obs: jax.Array   # (H * W * 3,) float32


def _import_navix():
    import navix  # noqa: F401  (slow: ~5 s; imported only when a Navix task is built)

    return navix


def _positions(entity) -> np.ndarray:
    return np.asarray(entity.position).reshape(-1, 2)


def _symbol_grid(nstate, H, W):
    """(H, W, 3) uint8 symbolic grid: Navix's, with the player on top and the parking corner a wall."""
    import navix as nx

    sym = nx.observations.symbolic(nstate)
    p = nstate.get_player()
    player_sym = jnp.stack([jnp.asarray(TAG_PLAYER, jnp.uint8), jnp.asarray(0, jnp.uint8),
                            jnp.asarray(p.direction, jnp.uint8)])
    sym = sym.at[p.position[0], p.position[1]].set(player_sym)
    sym = sym.at[0, W - 1].set(jnp.asarray([TAG_WALL, WALL_COLOUR, 0], jnp.uint8))
    return sym


def _observe(nstate, H, W):
    sym = _symbol_grid(nstate, H, W).astype(jnp.float32)
    return (sym / jnp.asarray(CHANNEL_MAX)).reshape(-1)


def _fix_initial(ts):
    """Clear events; KeyCorridor: floor under the doors, ``open=2`` door closed and locked (module docstring)."""
    from navix.states import EventsManager

    s = ts.state
    ents = dict(s.entities)
    grid = s.grid
    if "door" in ents:
        d = ents["door"]
        ents["door"] = d.replace(open=jnp.where(d.open == 1, d.open, jnp.zeros_like(d.open)))
        pos = d.position.reshape(-1, 2)
        grid = grid.at[pos[:, 0], pos[:, 1]].set(0)
    return ts.replace(state=s.replace(grid=grid, entities=ents, events=EventsManager()))


def _cast_like(tree, ref):
    return jax.tree.map(lambda x, r: jnp.asarray(x, r.dtype), tree, ref)


def _make_step(env, ref_ts, H, W, ball_name: Optional[str], has_key: bool):
    """Our step: one-hand pickup, our drop and ball pickup, then Navix's transition without reset."""
    from navix.components import DISCARD_PILE_COORDS
    from navix.grid import positions_equal, translate
    from navix.states import EventsManager

    discard = jnp.asarray(DISCARD_PILE_COORDS, jnp.int32)

    def at_discard(pos):
        return jnp.all(pos == discard, axis=-1)

    def pre(s, a):
        """Drop and ball pickup, applied to the state before Navix's transition."""
        ents = dict(s.entities)
        player = s.get_player()
        pocket = player.pocket
        front = translate(player.position, player.direction)
        occupied = jnp.asarray(False)
        for e in ents.values():
            occupied = occupied | jnp.any(positions_equal(e.position.reshape(-1, 2), front))
        free = (s.grid[front[0], front[1]] == 0) & ~occupied
        can_drop = (a == DROP) & (pocket != EMPTY_POCKET) & free
        if has_key:
            k = ents["key"]
            sel = can_drop & at_discard(k.position) & (k.id == pocket)
            ents["key"] = k.replace(position=jnp.where(sel[:, None], front, k.position))
        new_pocket = jnp.where(can_drop, EMPTY_POCKET, pocket)
        if ball_name is not None:
            b = ents[ball_name]
            sel = can_drop & (pocket == BALL_POCKET) & at_discard(b.position)
            pos = jnp.where(sel[:, None], front, b.position)
            grab = (a == PICKUP) & (pocket == EMPTY_POCKET) & positions_equal(b.position, front)
            pos = jnp.where(grab[:, None], discard, pos)
            new_pocket = jnp.where(jnp.any(grab), BALL_POCKET, new_pocket)
            ents[ball_name] = b.replace(position=pos)
        ents["player"] = player.replace(pocket=jnp.asarray(new_pocket, jnp.int32))[None]
        return s.replace(entities=ents)

    def step(state: NavixState, action):
        a = jnp.asarray(action, jnp.int32).reshape(())
        ts = state.timestep
        s = ts.state.replace(events=EventsManager())
        pocket = s.get_player().pocket
        nav_a = jnp.where((a == DROP) | ((a == PICKUP) & (pocket != EMPTY_POCKET)), DONE, a)
        if has_key or ball_name is not None:
            s = pre(s, a)
        ts2 = env._step(ts.replace(state=s), nav_a)        # transition, no auto-reset
        ts2 = ts2.replace(step_type=jnp.zeros((), jnp.int32), action=a)
        ts2 = _cast_like(ts2, ref_ts)
        return NavixState(ts2, _observe(ts2.state, H, W)), jnp.asarray(False)

    return step


# --------------------------------------------------------------------------------------- planner
@dataclass
class _World:
    """Abstract copy of the map for planning, mirroring ``step``'s rules."""

    wall: np.ndarray
    doors: dict                   # (r, c) -> [locked: bool, open: bool, requires: int]
    key: Optional[tuple]          # key cell, None when held
    key_id: int
    ball: Optional[tuple]         # ball cell, None when held
    goal: Optional[tuple]
    pos: tuple
    dir: int
    hand: str = "nothing"         # "nothing" | "key" | "ball"
    actions: list = field(default_factory=list)

    def front(self, pos=None, d=None):
        pos = self.pos if pos is None else pos
        d = self.dir if d is None else d
        return (pos[0] + DIRS[d][0], pos[1] + DIRS[d][1])

    def blocked(self, cell):
        if self.wall[cell]:
            return True
        if cell == self.key or cell == self.ball:
            return True
        door = self.doors.get(cell)
        return door is not None and not door[1] and door[0]

    def free(self, cell):
        return (not self.wall[cell] and cell not in self.doors and cell != self.key
                and cell != self.ball and cell != self.goal)

    def apply(self, a):
        self.actions.append(int(a))
        f = self.front()
        if a == LEFT:
            self.dir = (self.dir + 3) % 4
        elif a == RIGHT:
            self.dir = (self.dir + 1) % 4
        elif a == FORWARD:
            door = self.doors.get(f)
            if not self.blocked(f) and not (door is not None and not door[1]):
                self.pos = f
        elif a == PICKUP and self.hand == "nothing":
            if f == self.key:
                self.key, self.hand = None, "key"
            elif f == self.ball:
                self.ball, self.hand = None, "ball"
        elif a == DROP and self.hand != "nothing" and self.free(f):
            if self.hand == "key":
                self.key = f
            else:
                self.ball = f
            self.hand = "nothing"
        elif a == TOGGLE and f in self.doors:
            door = self.doors[f]
            if not door[1] and (not door[0] or (self.hand == "key" and self.key_id == door[2])):
                door[0], door[1] = False, True

    def leg(self, target):
        """Shortest action sequence (turns, forwards, opening unlocked doors on the way) to a pose
        with ``target(pos, dir)``; applies it."""
        start = (self.pos, self.dir)
        dist = {start: 0}
        prev = {}
        heap = [(0, 0, start)]
        tie = 1
        goal_pose = None
        while heap:
            c, _, pose = heapq.heappop(heap)
            if c > dist[pose]:
                continue
            if target(*pose):
                goal_pose = pose
                break
            pos, d = pose
            f = self.front(pos, d)
            moves = [((pos, (d + 3) % 4), (LEFT,)), ((pos, (d + 1) % 4), (RIGHT,))]
            if not self.blocked(f):
                door = self.doors.get(f)
                moves.append(((f, d), (TOGGLE, FORWARD) if door is not None and not door[1]
                              else (FORWARD,)))
            for nxt, acts in moves:
                nc = c + len(acts)
                if nc < dist.get(nxt, 1 << 30):
                    dist[nxt], prev[nxt] = nc, (pose, acts)
                    heapq.heappush(heap, (nc, tie, nxt))
                    tie += 1
        if goal_pose is None:
            raise RuntimeError("Navix planner: target unreachable on this layout")
        seq = []
        pose = goal_pose
        while pose != start:
            pose, acts = prev[pose]
            seq[:0] = acts
        for a in seq:
            self.apply(a)

    def face(self, cell):
        self.leg(lambda pos, d: self.front(pos, d) == cell)

    def turn_to(self, d):
        delta = (d - self.dir) % 4
        for a in {0: (), 1: (RIGHT,), 2: (RIGHT, RIGHT), 3: (LEFT,)}[delta]:
            self.apply(a)


def _plan(world: _World, family: str) -> list:
    """The scripted solution (see module docstring); returns the action list."""
    locked = [c for c, d in world.doors.items() if d[0] and d[2] == world.key_id]
    if family in ("doorkey", "keycorridor"):
        world.face(world.key)
        world.apply(PICKUP)
        world.face(locked[0])
        world.apply(TOGGLE)
    if family == "keycorridor":
        target = world.ball
        world.face(target)
        facing = world.dir
        # drop the key on a free neighbour (fewest turns first), face the ball again, pick it up
        order = [(facing + k) % 4 for k in (1, 3, 2)]
        spot = next((d for d in order if world.free(world.front(d=d))), None)
        if spot is None:
            raise RuntimeError("Navix planner: nowhere to drop the key next to the ball")
        world.turn_to(spot)
        world.apply(DROP)
        world.turn_to(facing)
        world.apply(PICKUP)
    else:
        world.leg(lambda pos, d: pos == world.goal)
    return list(world.actions)


# --------------------------------------------------------------------------------------- build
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


def _family(name):
    return re.match(r"navix-(empty|fourrooms|doorkey|keycorridor)", name).group(1)


@lru_cache(maxsize=None)
def _build(name: str, layout_seed: int) -> _Built:
    nx = _import_navix()
    from navix.entities import Ball, Goal
    from navix.rendering.cache import RenderingCache

    from ucgr.envs.layouts import Layout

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

    wall = sym[..., 0] == TAG_WALL
    doors = {}
    if "door" in ents:
        d = ents["door"]
        for p, req, op in zip(_positions(d), np.asarray(d.requires).reshape(-1),
                              np.asarray(d.open).reshape(-1)):
            doors[(int(p[0]), int(p[1]))] = [bool(req != -1), bool(op == 1), int(req)]
    door_cells = tuple(sorted(doors))

    # layout: '#' walls, 'R' start, 'G' reachable, '.' unreachable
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
    rows = []
    for r in range(H):
        rows.append("".join("#" if wall[r, c] else "R" if (r, c) == start else
                            "G" if seen[r, c] else "." for c in range(W)))
    layout = Layout(name=f"{name}-seed{layout_seed}", grid=tuple(rows))

    world = _World(
        wall=wall, doors={k: list(v) for k, v in doors.items()},
        key=tuple(int(v) for v in _positions(ents["key"])[0]) if has_key else None,
        key_id=int(np.asarray(ents["key"].id).reshape(-1)[0]) if has_key else -2,
        ball=tuple(int(v) for v in _positions(ents[ball_name])[0]) if ball_name else None,
        goal=goal_cell, pos=start, dir=start_dir)
    family = _family(name)
    plan = _plan(world, family)

    # jit-wrapped, the step is traced once per task and shape: the loop's prefill, training and
    # evaluation rollouts reuse that trace instead of re-running Navix's Python each time.
    step = jax.jit(step)
    replay_fn = _make_replay(step, init_ts, init_obs)
    solved_obs = _run_replay(replay_fn, plan)[0][-1]
    built = _Built(env=env, step=step, init_ts=init_ts, init_obs=init_obs, H=H, W=W, family=family,
                   door_cells=door_cells, has_key=has_key, has_ball=ball_name is not None,
                   goal_cell=goal_cell, start=start, start_dir=start_dir, layout=layout,
                   plan=tuple(plan), solved_obs=solved_obs, replay=replay_fn)
    # the replayed script must solve the task in the real dynamics
    sub = np.asarray(jax.jit(_decoder(built))(solved_obs))
    ok = sub[4] == 1.0 if family == "keycorridor" else tuple(sub[:2].astype(int)) == goal_cell
    if not ok or (world.pos != tuple(sub[:2].astype(int))):
        raise RuntimeError(f"{name}: the scripted solution does not solve the task "
                           f"(achieved {sub.tolist()}, planner pose {world.pos})")
    return built


def _decoder(b: _Built):
    """obs (..., H*W*3) -> substate goal (..., 5 + n_doors)."""
    H, W = b.H, b.W
    doors = b.door_cells

    def decode(obs):
        obs = jnp.asarray(obs, jnp.float32)
        lead = obs.shape[:-1]
        g = obs[..., : H * W * 3].reshape(lead + (H, W, 3))
        tag = jnp.round(g[..., 0] * CHANNEL_MAX[0])
        state = jnp.round(g[..., 2] * CHANNEL_MAX[2])
        is_p = (tag == TAG_PLAYER).reshape(lead + (H * W,))
        idx = jnp.argmax(is_p, axis=-1)
        pos = jnp.stack([idx // W, idx % W], axis=-1).astype(jnp.float32)
        flat_tag = tag.reshape(lead + (H * W,))
        key = (jnp.asarray(b.has_key) & ~jnp.any(flat_tag == TAG_KEY, axis=-1))
        ball = (jnp.asarray(b.has_ball) & ~jnp.any(flat_tag == TAG_BALL, axis=-1))
        key, ball = key.astype(jnp.float32), ball.astype(jnp.float32)
        carry = jnp.stack([1.0 - key - ball, key, ball], axis=-1)
        if doors:
            opened = [((tag[..., r, c] == TAG_PLAYER) | ((tag[..., r, c] == TAG_DOOR) & (state[..., r, c] == 0)))
                      for r, c in doors]
            door_v = jnp.stack(opened, axis=-1).astype(jnp.float32)
        else:
            door_v = jnp.zeros(lead + (1,), jnp.float32)
        return jnp.concatenate([pos, carry, door_v], axis=-1)

    return decode


OBS_CODINGS = ("onehot", "onehot+player", "compact", "scaled")


def _cell_codes(obs, H: int, W: int):
    """The integer tag, colour and state of every cell, ``(..., H * W, 3)``, from the scaled grid."""
    g = jnp.round(jnp.asarray(obs, jnp.float32).reshape(obs.shape[:-1] + (H * W, 3)) * CHANNEL_MAX)
    return g.astype(jnp.int32)


def onehot_features(obs, H: int, W: int):
    """The networks' view of a symbolic grid (``navix_obs="onehot"``): per cell, one-hot entity tag
    (0-10), colour (0-5) and state (0-3), flattened. A direction or a door state is then its own
    input unit instead of a fraction in one channel, which an MLP otherwise has to decode per cell."""
    g = _cell_codes(obs, H, W)
    parts = [jax.nn.one_hot(g[..., i], int(CHANNEL_MAX[i]) + 1) for i in range(3)]
    return jnp.concatenate(parts, axis=-1).reshape(obs.shape[:-1] + (-1,))


def player_features(obs, H: int, W: int):
    """The player's row, column and direction, each one-hot (``H + W + 4`` units), decoded from the
    grid. In the grid coding the direction is a unit of the player's own cell, so a network has to
    learn what "facing south" means separately in every cell; here it is one unit everywhere."""
    g = _cell_codes(obs, H, W)
    cell = jnp.argmax(g[..., 0] == TAG_PLAYER, axis=-1)
    direction = jnp.take_along_axis(g[..., 2], cell[..., None], axis=-1)[..., 0]
    return jnp.concatenate([jax.nn.one_hot(cell // W, H), jax.nn.one_hot(cell % W, W),
                            jax.nn.one_hot(direction, 4)], axis=-1)


def compact_features(obs, b: "_Built"):
    """What changes in a task's one fixed layout, one-hot (``navix_obs="compact"``): the player's
    row, column and direction, what it holds, the key's and the ball's row and column (zeros while
    held; only where the task has them) and each door's state (open, closed, locked; a player in
    the doorway counts as open). 23 units on Empty 8x8 and 45 on FourRooms instead of the grid's
    1,344 and 7,581: the walls, the same in every state, are left out."""
    H, W = b.H, b.W
    g = _cell_codes(obs, H, W)
    tag, state = g[..., 0], g[..., 2]
    parts = [player_features(obs, H, W), jax.nn.one_hot(_decoder(b)(obs)[..., 2:5].argmax(-1), 3)]
    for present, t in ((b.has_key, TAG_KEY), (b.has_ball, TAG_BALL)):
        if present:
            here = tag == t
            cell = jnp.argmax(here, axis=-1)
            on = jnp.any(here, axis=-1, keepdims=True).astype(jnp.float32)
            parts += [jax.nn.one_hot(cell // W, H) * on, jax.nn.one_hot(cell % W, W) * on]
    for r, c in b.door_cells:
        i = r * W + c
        parts.append(jax.nn.one_hot(jnp.where(tag[..., i] == TAG_PLAYER, 0, state[..., i]), 3))
    return jnp.concatenate(parts, axis=-1)


def make_navix(name: str, goal: str = "substate", *, layout_seed: int = 0,
               episode_length: Optional[int] = None, obs_coding: str = "compact") -> Task:
    """Build the Navix task ``name`` (see :func:`names`) in goal space ``goal``.

    ``layout_seed`` picks the one fixed layout (``PRNGKey(layout_seed)`` for Navix's reset);
    ``episode_length`` defaults to MiniGrid's value for the task (module docstring);
    ``obs_coding`` is what the networks see of the grid: ``"onehot"`` (:func:`onehot_features`),
    ``"onehot+player"`` (that and :func:`player_features`), ``"compact"`` (:func:`compact_features`)
    or ``"scaled"`` (the observation itself).
    """
    if obs_coding not in OBS_CODINGS:
        raise ValueError(f"obs_coding must be one of {OBS_CODINGS}, got {obs_coding!r}")
    if goal not in GOAL_SPACES:
        raise ValueError(f"Navix goal space must be one of {GOAL_SPACES}, got {goal!r}")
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
        del key  # one fixed layout and start (module docstring)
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
        goal_dim = 5 + max(1, len(b.door_cells))
        goal_of = decode

        def success(obs, g):
            return rule(decode(obs), g)

        def distance(obs, g):
            return manhattan(decode(obs), g)

        def goal_xy(g):
            return jnp.asarray(g, jnp.float32)[..., :2]

        base = np.asarray(jax.jit(decode)(init_obs))

        def xy_to_goal(xy):
            xy = jnp.asarray(xy, jnp.float32)[..., :2]
            rest = jnp.broadcast_to(jnp.asarray(base[2:]), xy.shape[:-1] + base[2:].shape)
            return jnp.concatenate([xy, rest], axis=-1)

        full_distance = None
        solved = np.asarray(jax.jit(decode)(b.solved_obs), np.float32)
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
        goal_features=features if goal == "full" else None,
        notes=(f"{navix_id(name)}, one fixed layout (layout_seed={layout_seed}); one evaluation "
               f"goal: easy and hard are the same set; scripted solution {len(b.plan)} actions; "
               f"episodes end at the time limit only"),
    )


def solution(name: str, layout_seed: int = 0) -> list:
    """The scripted action sequence whose end state defines the evaluation goal."""
    return list(_build(name, int(layout_seed)).plan)


def replay(name: str, actions, layout_seed: int = 0):
    """Run ``actions`` from the task's reset state through its ``step`` (one compiled scan per
    task, padded with no-ops to a multiple of 128). Returns numpy arrays, one row per action:
    obs after the action ``(n, obs_dim)``, terminated ``(n,)``, Navix's step counter ``(n,)``."""
    return _run_replay(_build(name, int(layout_seed)).replay, list(actions))


def ascii_grid(obs, H: int, W: int) -> str:
    """A text picture of an observation (debugging): # wall, . floor, D/d door closed/open, K key,
    B ball, G goal, P player."""
    g = np.round(np.asarray(obs, np.float32).reshape(H, W, 3) * CHANNEL_MAX).astype(int)
    ch = {TAG_FLOOR: ".", TAG_WALL: "#", TAG_KEY: "K", TAG_BALL: "B", TAG_GOAL: "G", TAG_PLAYER: "P"}
    out = []
    for r in range(H):
        out.append("".join(("d" if g[r, c, 2] == 0 else "D") if g[r, c, 0] == TAG_DOOR
                           else ch.get(int(g[r, c, 0]), "?") for c in range(W)))
    return "\n".join(out)

"""Reading an observation: the substate goal decoder and the networks' input codings.

Everything is decoded from the observation vector alone (the player's tag, missing objects, and
the doors: at the fixed draw's cells, or, where layouts are drawn, counted), so goals and features
need no simulator state. See docs/navix.md.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ucgr.envs.navix.registry import (CHANNEL_MAX, DIRS, TAG_BALL, TAG_DOOR, TAG_FLOOR, TAG_GOAL, TAG_KEY,
                                      TAG_PLAYER, TAG_WALL, WALL_COLOUR, Substate)
from ucgr.envs.spec import NAVIX_OBS


def cell_codes(obs, H: int, W: int, xp=jnp):
    """The integer tag, colour and state of every cell, ``(..., H * W, 3)`` int32, from the scaled
    observation ``(..., H * W * 3)`` (the inverse of ``dynamics.observe``). ``xp=np`` reads it on the
    host, in numpy."""
    g = xp.round(xp.asarray(obs, xp.float32).reshape(obs.shape[:-1] + (H * W, 3)) * CHANNEL_MAX)
    return g.astype(xp.int32)


def substate_decoder(built, drawn: bool = False):
    """obs (..., H*W*3) -> substate goal (..., 5 + n_doors), fields as ``registry.Substate`` names
    them, for the built task ``built`` (a ``build.BuiltTask``: its H, W, objects and door cells).

    The door flags: each door's open flag at the fixed draw's cells, in row-major order; with
    ``drawn`` (a new layout every episode, doors elsewhere in each) the number of open doors as a
    thermometer, flag i set when more than i doors are open, which means the same in every layout.
    A door the grid does not show is under the player, so open (the task's door count is fixed)."""
    H, W = built.H, built.W
    doors = built.door_cells

    def decode(obs):
        obs = jnp.asarray(obs, jnp.float32)
        lead = obs.shape[:-1]
        codes = cell_codes(obs[..., : H * W * 3], H, W)
        tag, state = codes[..., 0], codes[..., 2]           # (..., H * W)
        idx = jnp.argmax(tag == TAG_PLAYER, axis=-1)
        pos = jnp.stack([idx // W, idx % W], axis=-1).astype(jnp.float32)
        key = (jnp.asarray(built.has_key) & ~jnp.any(tag == TAG_KEY, axis=-1))
        ball = (jnp.asarray(built.has_ball) & ~jnp.any(tag == TAG_BALL, axis=-1))
        key, ball = key.astype(jnp.float32), ball.astype(jnp.float32)
        held = jnp.stack([1.0 - key - ball, key, ball], axis=-1)
        if doors and drawn:
            shown = jnp.sum(tag == TAG_DOOR, axis=-1)
            is_open = (tag == TAG_DOOR) & (state == 0)
            n_open = jnp.sum(is_open, axis=-1) + len(doors) - shown
            door_v = (n_open[..., None] > jnp.arange(len(doors))).astype(jnp.float32)
        elif doors:
            cells = [r * W + c for r, c in doors]
            opened = [(tag[..., i] == TAG_PLAYER) | ((tag[..., i] == TAG_DOOR) & (state[..., i] == 0)) for i in cells]
            door_v = jnp.stack(opened, axis=-1).astype(jnp.float32)
        else:
            door_v = jnp.zeros(lead + (1,), jnp.float32)
        return jnp.concatenate([pos, held, door_v], axis=-1)

    return decode


OBS_CODINGS = NAVIX_OBS   # one definition: the registry's (ucgr.envs.registry)


def cell_onehot_goal(H: int, W: int, keep_raw: bool = False):
    """substate goal -> network input: the cell's row and column one-hot, the rest as it is (and,
    with ``keep_raw``, the goal's own numbers after them).

    A raw (row, col) pair makes psi(g) a smooth function of the coordinates, while reachability in a
    grid with walls is not (two cells either side of a wall are far apart); one-hot cells let every
    cell have its own embedding, as the compact observation gives the player's cell."""
    def code(g):
        g = jnp.asarray(g, jnp.float32)
        cell = jnp.round(g[..., Substate.CELL]).astype(jnp.int32)
        parts = [jax.nn.one_hot(cell[..., 0], H), jax.nn.one_hot(cell[..., 1], W), g[..., Substate.CELL.stop:]]
        return jnp.concatenate(parts + ([g[..., Substate.CELL]] if keep_raw else []), -1)
    return code


def onehot_features(obs, H: int, W: int):
    """The networks' view of a symbolic grid (``navix_obs="onehot"``): per cell, one-hot entity tag
    (0-10), colour (0-5) and state (0-3), flattened. A direction or a door state is then its own
    input unit instead of a fraction in one channel, which an MLP otherwise has to decode per cell."""
    g = cell_codes(obs, H, W)
    parts = [jax.nn.one_hot(g[..., i], int(CHANNEL_MAX[i]) + 1) for i in range(3)]
    return jnp.concatenate(parts, axis=-1).reshape(obs.shape[:-1] + (-1,))


def player_features(obs, H: int, W: int):
    """The player's row, column and direction, each one-hot (``H + W + 4`` units), decoded from the
    grid. In the grid coding the direction is a unit of the player's own cell, so a network has to
    learn what "facing south" means separately in every cell; here it is one unit everywhere."""
    g = cell_codes(obs, H, W)
    cell = jnp.argmax(g[..., 0] == TAG_PLAYER, axis=-1)
    direction = jnp.take_along_axis(g[..., 2], cell[..., None], axis=-1)[..., 0]
    return jnp.concatenate([jax.nn.one_hot(cell // W, H), jax.nn.one_hot(cell % W, W),
                            jax.nn.one_hot(direction, 4)], axis=-1)


def compact_features(obs, built):
    """What changes in a task's one fixed layout, one-hot (``navix_obs="compact"``): the player's
    row, column and direction, what it holds, the key's and the ball's row and column (zeros while
    held; only where the task has them) and each door's state (open, closed, locked; a player in
    the doorway counts as open). 23 units on Empty 8x8 and 45 on FourRooms instead of the grid's
    1,344 and 7,581: the walls, the same in every state, are left out."""
    H, W = built.H, built.W
    g = cell_codes(obs, H, W)
    tag, state = g[..., 0], g[..., 2]
    parts = [player_features(obs, H, W), jax.nn.one_hot(substate_decoder(built)(obs)[..., Substate.HELD].argmax(-1), 3)]
    for present, t in ((built.has_key, TAG_KEY), (built.has_ball, TAG_BALL)):
        if present:
            here = tag == t
            cell = jnp.argmax(here, axis=-1)
            on = jnp.any(here, axis=-1, keepdims=True).astype(jnp.float32)
            parts += [jax.nn.one_hot(cell // W, H) * on, jax.nn.one_hot(cell % W, W) * on]
    for r, c in built.door_cells:
        i = r * W + c
        parts.append(jax.nn.one_hot(jnp.where(tag[..., i] == TAG_PLAYER, 0, state[..., i]), 3))
    return jnp.concatenate(parts, axis=-1)


def ascii_grid(obs, H: int, W: int) -> str:
    """A text picture of an observation (debugging): # wall, . floor, D/d door closed/open, K key,
    B ball, G goal, P player."""
    g = cell_codes(np.asarray(obs), H, W, np).reshape(H, W, 3)
    ch = {TAG_FLOOR: ".", TAG_WALL: "#", TAG_KEY: "K", TAG_BALL: "B", TAG_GOAL: "G", TAG_PLAYER: "P"}
    out = []
    for r in range(H):
        out.append("".join(("d" if g[r, c, 2] == 0 else "D") if g[r, c, 0] == TAG_DOOR
                           else ch.get(int(g[r, c, 0]), "?") for c in range(W)))
    return "\n".join(out)


class CellsCoding:
    """The task-sized grid coding (``navix_obs="cells"``): one-hot over the values a task's cells can
    take, derived from the task itself by :func:`cells_coding`, the cells that are the same in every
    state left out.

    Per kept cell, one unit per entity tag the cell can show but one (only where it can show more
    than one; no unit set: floor, or the first of its tags where floor is not one of them),
    and, for the tags with more than one colour or state that can appear more than once on a grid
    (KeyCorridor's doors), the cell's colour and state one-hot. An entity that is at most once on a
    grid (the player, the key, the ball, DoorKey's door) has its colour and state coded once, after
    the cells (the player's direction is 4 units, not 4 per cell); all zero while it is off the grid.

    ``tags``: (HW,) tuple of sorted tuples, the tags each cell can show; ``colours``, ``states``:
    tag -> sorted tuple of the values it takes; ``unique``: the tags at most once on a grid;
    ``n_units`` the input width. ``encode`` is jittable, ``decode`` (numpy) its inverse."""

    def __init__(self, H: int, W: int, tags: tuple, colours: dict, states: dict, unique: frozenset):
        self.H, self.W = H, W
        self.tags, self.colours, self.states, self.unique = tags, colours, states, frozenset(unique)
        values = (colours, states)
        # per-cell channels: for the tags that vary in a channel and are not unique
        self.cell_tags = tuple(frozenset(t for t in sorted(values[k]) if len(values[k][t]) > 1 and t not in unique)
                               for k in range(2))
        self.glob = tuple((t, k + 1, values[k][t]) for t in sorted(unique) for k in range(2)
                          if len(values[k].get(t, ())) > 1)
        cell, chan, val = [], [], []
        self.kept = []
        for c, ts in enumerate(tags):
            before = len(cell)
            if len(ts) > 1:   # the reference tag (floor where it can be) is the cell with no tag unit set
                rest = [t for t in ts if t != self.reference(ts)]
                cell += [c] * len(rest); chan += [0] * len(rest); val += rest
            for k in range(2):
                vs = sorted({v for t in ts if t in self.cell_tags[k] for v in values[k][t]})
                cell += [c] * len(vs); chan += [k + 1] * len(vs); val += vs
            if len(cell) > before:
                self.kept.append(c)
        self.unit_cell, self.unit_chan, self.unit_val = (np.asarray(a, np.int32) for a in (cell, chan, val))
        member = np.ones((3, int(CHANNEL_MAX[0]) + 1), bool)
        for k in range(2):
            member[k + 1] = False
            member[k + 1, sorted(self.cell_tags[k])] = True
        self.member = member
        self.n_units = len(cell) + sum(len(vs) for _, _, vs in self.glob)

    @staticmethod
    def reference(ts: tuple) -> int:
        """The tag a cell that can show ``ts`` codes with no unit (one fewer input, the same
        information: a first layer's bias stands for it): floor where it is one of them."""
        return TAG_FLOOR if TAG_FLOOR in ts else ts[0]

    def encode(self, obs):
        """obs (..., H*W*3) -> (..., n_units) float32."""
        g = cell_codes(obs, self.H, self.W)
        sel = g[..., self.unit_cell, self.unit_chan]
        tag_at = g[..., self.unit_cell, 0]
        ok = jnp.asarray(self.member)[self.unit_chan, tag_at]
        parts = [((sel == self.unit_val) & ok).astype(jnp.float32)]
        tag = g[..., 0]
        for t, k, vs in self.glob:
            here = tag == t
            v = jnp.sum(jnp.where(here, g[..., k], 0), axis=-1)
            on = jnp.any(here, axis=-1)
            parts.append(((v[..., None] == jnp.asarray(vs)) & on[..., None]).astype(jnp.float32))
        return jnp.concatenate(parts, axis=-1)

    def decode(self, x) -> np.ndarray:
        """(..., n_units) -> the codes of every cell (..., H*W, 3) int32, as ``cell_codes`` gives
        them (numpy). Raises ValueError where a cell it codes has no tag or two."""
        x = np.asarray(x) > 0.5
        lead = x.shape[:-1]
        x = x.reshape(-1, x.shape[-1])
        n, HW = len(self.unit_cell), self.H * self.W
        out = np.zeros((len(x), HW, 3), np.int32)
        out[..., 0] = [self.reference(ts) for ts in self.tags]
        count = np.zeros((len(x), HW, 3), np.int32)
        for i in range(n):
            c, k = self.unit_cell[i], self.unit_chan[i]
            on = x[:, i]
            out[on, c, k] = self.unit_val[i]
            count[:, c, k] += on
        multi = np.array([len(ts) > 1 for ts in self.tags])
        if (count[:, multi, 0] > 1).any():
            raise ValueError("a coded cell with two tags")
        tag = out[..., 0]
        for k, values in ((1, self.colours), (2, self.states)):
            own = np.zeros(int(CHANNEL_MAX[0]) + 1, np.int32)
            for t, vs in values.items():
                own[t] = vs[0]
            coded = self.member[k][tag]
            out[..., k] = np.where(coded, out[..., k], own[tag])
        at = n
        for t, k, vs in self.glob:
            hot = x[:, at:at + len(vs)]
            at += len(vs)
            v = np.asarray(vs)[hot.argmax(-1)]
            out[..., k] = np.where(tag == t, v[:, None], out[..., k])
        return out.reshape(lead + (HW, 3))


def cells_coding(codes, H: int, W: int, doors_open_close: bool = True) -> CellsCoding:
    """The ``cells`` coding of a task from the codes of its draws (``(n, H*W, 3)``, the symbolic
    grids of ``n`` resets; one for a fixed layout) and the rules of what can change in an episode:

    - the player walks over every cell that is not a wall in some draw, facing any of 4 ways;
    - a key or a ball is picked up (the cell shows floor) and can be dropped on any such cell, and the
      goal tile is placed on any of them (Navix draws its cell);
    - a door opens, closes and unlocks (states 0, 1, 2), and, where the walls move between draws
      (DoorKey's wall column), can stand on any cell that is a wall in one draw and open in another;
    - a tag's colours are those it shows in the draws; it is unique if no draw shows it twice.

    A cell that can show only one value (a wall in every draw) is left out."""
    codes = np.asarray(codes, np.int32).reshape(-1, H * W, 3)
    tag = codes[..., 0]
    present = sorted({int(t) for t in np.unique(tag)})
    colours = {t: set(codes[..., 1][tag == t].tolist()) for t in present}
    states = {t: set(codes[..., 2][tag == t].tolist()) for t in present}
    colours.setdefault(TAG_PLAYER, {0}); states[TAG_PLAYER] = {0, 1, 2, 3}
    colours.setdefault(TAG_FLOOR, {0}); states.setdefault(TAG_FLOOR, {0})
    if TAG_DOOR in present and doors_open_close:
        states[TAG_DOOR] |= {0, 1, 2}
    unique = frozenset(t for t in present + [TAG_PLAYER] if (tag == t).sum(-1).max() <= 1)
    open_ = np.any(tag != TAG_WALL, axis=0)
    wall_some = np.any(tag == TAG_WALL, axis=0)
    placed = [t for t in (TAG_KEY, TAG_BALL, TAG_GOAL) if t in present]
    cells = []
    for c in range(H * W):
        ts = {int(t) for t in np.unique(tag[:, c])}
        if open_[c]:
            ts |= {TAG_FLOOR, TAG_PLAYER, *placed}
            if TAG_DOOR in present and wall_some[c]:
                ts.add(TAG_DOOR)
        cells.append(tuple(sorted(ts)))
    as_tuples = lambda d: {t: tuple(sorted(v)) for t, v in d.items()}
    return CellsCoding(H, W, tuple(cells), as_tuples(colours), as_tuples(states), unique)


#: MiniGrid's first-person view: 7 x 7 cells, the player in the middle of the bottom row, facing up
VIEW_SIZE = 7


def view_offsets(size: int = VIEW_SIZE) -> np.ndarray:
    """(4, size * size - 1, 2): the (d_row, d_col) from the player of each cell of its view, for each
    direction (``registry.DIRS``), in the view's row-major order (the farthest row first), the
    player's own cell left out. Facing direction d, right is d + 1 (the planner's RIGHT)."""
    out = []
    for d in range(4):
        (fr, fc), (rr, rc) = DIRS[d], DIRS[(d + 1) % 4]
        out.append([(a * fr + b * rr, a * fc + b * rc)
                    for a in range(size - 1, -1, -1) for b in range(-(size // 2), size // 2 + 1) if (a, b) != (0, 0)])
    return np.asarray(out, np.int32)


class ViewCoding:
    """The first-person view (part of ``navix_obs="view"`` and ``"cells+view"``): what MiniGrid's
    agents see, the 7 x 7 cells ahead of the player turned with it, each cell one-hot over the
    values the task's cells take (from its :class:`CellsCoding`: a unit per tag but floor, the
    colour and the state only for tags where they vary). A cell off the grid reads as wall. Unlike
    MiniGrid, walls do not hide what is behind them: the view is a window, not a line of sight.

    The same wall or door in front of the player is the same input in every layout and at every
    cell, which the absolute map of ``cells`` codes separately per cell."""

    def __init__(self, cells: CellsCoding, size: int = VIEW_SIZE):
        self.H, self.W = cells.H, cells.W
        tags = sorted(({t for ts in cells.tags for t in ts} - {TAG_PLAYER}) | {TAG_WALL})
        self.tag_vals = np.asarray([t for t in tags if t != TAG_FLOOR], np.int32)
        self.offsets = view_offsets(size)
        chans = []
        for values in (cells.colours, cells.states):
            varied = [t for t in tags if len(values.get(t, ())) > 1]
            vs = sorted({v for t in varied for v in values[t]})
            chans.append((np.asarray(varied, np.int32), np.asarray(vs, np.int32)))
        self.chans = tuple(chans)
        per_cell = len(self.tag_vals) + sum(len(vs) for _, vs in self.chans)
        self.n_units = per_cell * self.offsets.shape[1]

    def seen(self, obs):
        """The codes of the view's cells, ``(..., size * size - 1, 3)`` int32 (off the grid: wall)."""
        H, W = self.H, self.W
        g = cell_codes(obs, H, W)
        idx = jnp.argmax(g[..., 0] == TAG_PLAYER, axis=-1)
        d = jnp.take_along_axis(g[..., 2], idx[..., None], axis=-1)[..., 0]
        off = jnp.asarray(self.offsets)[d]
        r, c = idx[..., None] // W + off[..., 0], idx[..., None] % W + off[..., 1]
        inside = (r >= 0) & (r < H) & (c >= 0) & (c < W)
        cells = jnp.take_along_axis(g, jnp.where(inside, r * W + c, 0)[..., None], axis=-2)
        return jnp.where(inside[..., None], cells, jnp.asarray([TAG_WALL, WALL_COLOUR, 0], jnp.int32))

    def encode(self, obs):
        """obs (..., H*W*3) -> (..., n_units) float32."""
        v = self.seen(obs)
        tag = v[..., 0]
        parts = [tag[..., None] == jnp.asarray(self.tag_vals)]
        for k, (varied, vs) in enumerate(self.chans, start=1):
            if len(vs):
                coded = jnp.any(tag[..., None] == jnp.asarray(varied), axis=-1, keepdims=True)
                parts.append((v[..., k:k + 1] == jnp.asarray(vs)) & coded)
        x = jnp.concatenate(parts, axis=-1).astype(jnp.float32)
        return x.reshape(x.shape[:-2] + (-1,))

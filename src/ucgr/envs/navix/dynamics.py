"""Navix's dynamics as these tasks use them: observation, initial state, step.

Wraps Navix's transition so that it follows MiniGrid where Navix 0.7.4 does not (one-hand pickup,
a working drop, a pick-up-able ball, passable KeyCorridor doors) and never terminates or resets;
the observation is the symbolic grid with the player drawn on top. Why each patch: docs/navix.md.
"""

from __future__ import annotations

from typing import Any, NamedTuple, Optional

import jax
import jax.numpy as jnp
import numpy as np

from ucgr.envs.navix.registry import (BALL_POCKET, CHANNEL_MAX, DONE, DROP, EMPTY_POCKET, PICKUP,
                                      TAG_PLAYER, TAG_WALL, WALL_COLOUR)


class NavixState(NamedTuple):
    timestep: Any    # navix.Timestep (its .state is navix's State)
    obs: jax.Array   # (H * W * 3,) float32


def import_navix():
    """The navix package, imported on first use (it is slow to import: only when a Navix task is built)."""
    import navix  # noqa: F401

    return navix


def positions(entity) -> np.ndarray:
    """(n, 2) numpy (row, col) of each of an entity's instances."""
    return np.asarray(entity.position).reshape(-1, 2)


def symbol_grid(nstate, H, W):
    """(H, W, 3) uint8 symbolic grid: Navix's, with the player on top and the parking corner a wall."""
    import navix as nx

    sym = nx.observations.symbolic(nstate)
    p = nstate.get_player()
    player_sym = jnp.stack([jnp.asarray(TAG_PLAYER, jnp.uint8), jnp.asarray(0, jnp.uint8),
                            jnp.asarray(p.direction, jnp.uint8)])
    sym = sym.at[p.position[0], p.position[1]].set(player_sym)
    sym = sym.at[0, W - 1].set(jnp.asarray([TAG_WALL, WALL_COLOUR, 0], jnp.uint8))
    return sym


def observe(nstate, H, W):
    """The observation (H * W * 3,) float32: :func:`symbol_grid` scaled by ``CHANNEL_MAX``."""
    sym = symbol_grid(nstate, H, W).astype(jnp.float32)
    return (sym / jnp.asarray(CHANNEL_MAX)).reshape(-1)


def fix_initial(ts):
    """Clear events; KeyCorridor: floor under the doors, ``open=2`` door closed and locked (docs/navix.md)."""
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


def cast_like(tree, ref):
    """``tree`` with each leaf cast to the dtype of ``ref``'s (a Timestep kept to one pytree type)."""
    return jax.tree.map(lambda x, r: jnp.asarray(x, r.dtype), tree, ref)


def make_step(env, ref_ts, H, W, ball_name: Optional[str], has_key: bool):
    """Our step, ``step(NavixState, action) -> (NavixState, False)``: one-hand pickup, our drop and
    ball pickup, then Navix's transition without reset."""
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
        ts2 = cast_like(ts2, ref_ts)
        return NavixState(ts2, observe(ts2.state, H, W)), jnp.asarray(False)

    return step

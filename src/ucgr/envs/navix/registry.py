"""The Navix tasks by name, and the symbols the other modules share.

Maps each ucgr name (``navix-empty``, ``navix-doorkey-5x5``, ...) to its Navix id, episode length
and description, without importing Navix, so that names can be checked and listed cheaply. Also
holds MiniGrid's action set and Navix's symbolic ids (see docs/navix.md).
"""

from __future__ import annotations

import re

import numpy as np

from ucgr.envs.spec import GOAL_SPACES, NAVIX_GOAL_INPUTS, NAVIX_GOALS, NAVIX_LAYOUTS  # noqa: F401  (one definition)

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


class Substate:
    """Where each field of a ``substate`` goal stands (``features.substate_decoder`` writes them):
    ``goal[..., Substate.CELL]`` is the player's (row, col), ``HELD`` what it holds one-hot
    (nothing, key, ball; ``KEY`` and ``BALL`` the last two flags), ``DOORS`` the door flags, which
    ``goal_fields="cell+held"`` leaves out (the goal is then ``BASE_DIM`` numbers)."""

    CELL = slice(0, 2)
    HELD = slice(2, 5)
    KEY = 3
    BALL = 4
    DOORS = slice(5, None)
    BASE_DIM = 5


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
    return lookup(name)[0]


def default_episode_length(name: str) -> int:
    return int(lookup(name)[1])


def description(name: str) -> str:
    return lookup(name)[2]


def family(name: str) -> str:
    """'empty', 'fourrooms', 'doorkey' or 'keycorridor'. Empty is one fixed map in Navix; the others'
    resets draw a layout."""
    lookup(name)
    return re.match(r"navix-(empty|fourrooms|doorkey|keycorridor)", name).group(1)


def lookup(name: str) -> tuple:
    """(Navix id, episode length, description) of the task ``name``; ValueError if it is unknown."""
    if name not in _SPECS:
        raise ValueError(f"unknown Navix task {name!r}; known: {', '.join(_SPECS)}")
    return _SPECS[name]

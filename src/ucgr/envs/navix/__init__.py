"""Navix gridworlds (MiniGrid in JAX) as :class:`~ucgr.envs.base.Task` objects.

One fixed layout per task, MiniGrid's actions and rules where Navix 0.7.4 departs from them, no
termination, goals decoded from the symbolic grid, and a scripted solution that defines the
evaluation goal. The design (tasks, patches, observation, goal spaces, success) is in docs/navix.md.

Modules: ``registry`` (task names, shared symbols), ``dynamics`` (observation and patched step),
``planner`` (scripted solutions), ``build`` (build, replay, self-check of a layout), ``features``
(goal decoding, network input codings), ``task`` (``make_navix``).
"""

from ucgr.envs.navix.registry import (ACTION_NAMES, BALL_POCKET, CHANNEL_MAX, DIRS, DONE, DROP,
                                      EMPTY_POCKET, FORWARD, GOAL_SPACES, LEFT, MAIN_TASKS,
                                      NUM_ACTIONS, PICKUP, RIGHT, TAG_BALL, TAG_DOOR, TAG_FLOOR,
                                      TAG_GOAL, TAG_KEY, TAG_PLAYER, TAG_WALL, TOGGLE, WALL_COLOUR,
                                      default_episode_length, description, known, names, navix_id)
from ucgr.envs.navix.dynamics import NavixState
from ucgr.envs.navix.features import (OBS_CODINGS, ascii_grid, compact_features, onehot_features,
                                      player_features)
from ucgr.envs.navix.build import REPLAY_CHUNK, _build, replay, solution
from ucgr.envs.navix.task import make_navix

__all__ = [
    "ACTION_NAMES", "BALL_POCKET", "CHANNEL_MAX", "DIRS", "DONE", "DROP", "EMPTY_POCKET", "FORWARD",
    "GOAL_SPACES", "LEFT", "MAIN_TASKS", "NUM_ACTIONS", "PICKUP", "RIGHT", "TAG_BALL", "TAG_DOOR",
    "TAG_FLOOR", "TAG_GOAL", "TAG_KEY", "TAG_PLAYER", "TAG_WALL", "TOGGLE", "WALL_COLOUR",
    "default_episode_length", "description", "known", "names", "navix_id",
    "NavixState",
    "OBS_CODINGS", "ascii_grid", "compact_features", "onehot_features", "player_features",
    "REPLAY_CHUNK", "_build", "replay", "solution",
    "make_navix",
]

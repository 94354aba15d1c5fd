"""The task registry: one :class:`TaskSpec` per task, at the ground floor.

Everything the rest of ucgr needs to know about a task without building it lives in its spec: its
family, goal spaces, whether its actions are discrete, its default episode length, whether its easy
and hard evaluation sets are one set, the unit of its distance, a one-line description and the
function that builds it. ``ucgr envs``, validation (``ucgr.config.validate``), sweeps and plots ask
the spec, so registering a task (:func:`register`) is all it takes for them to know it.

This module imports nothing heavy: no JAX, Brax or Navix (each builder imports its family's module
when it is called), and nothing of ``ucgr`` but :mod:`ucgr.errors`, so that ``ucgr.config`` and
``ucgr.envs`` can both import it.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Any, Callable, Optional, Union

from ucgr.errors import ConfigError, closest

GOAL_SPACES = ("substate", "full")
#: Navix network input codings (``ucgr.envs.navix.features``)
NAVIX_OBS = ("onehot", "onehot+player", "compact", "scaled")
#: Navix substate goal fields (``ucgr.envs.navix.task``): with or without each door's open flag
NAVIX_GOALS = ("cell+held+doors", "cell+held")
#: How the networks see a Navix substate goal: its numbers as they are, the cell one-hot, or both
NAVIX_GOAL_INPUTS = ("raw", "onehot", "onehot+raw")
#: Brax physics pipelines of the ant (``ucgr.envs.ant_maze``)
ANT_PIPELINES = ("mjx", "generalized", "positional", "spring")


@dataclass(frozen=True)
class TaskSpec:
    """What ucgr knows about a task before building it.

    ``build(spec, goal, **options)`` returns the :class:`~ucgr.envs.base.Task`; the options are
    ``maze``, ``success_radius``, ``episode_length`` (None: the task's default), ``navix_obs``,
    ``navix_goal``, ``navix_goal_input`` and ``pipeline`` (a builder ignores those that do not concern
    it). ``episode_length`` and ``layout`` may be callables, evaluated only when asked (they may import
    the family's module).
    """

    name: str
    family: str
    description: str
    build: Callable[..., Any]
    goal_spaces: tuple = GOAL_SPACES
    discrete: bool = False
    episode_length: Union[int, Callable[[], int], None] = None   # None: known once built (own maze file)
    same_eval_sets: bool = False          # easy and hard are one set (Navix: the one solving state)
    distance_unit: str = "maze cells"
    updates_per_round: int = 16           # default --updates-per-round (config.FAMILY_DEFAULTS)
    num_envs: int = 256                   # default --num-envs (config.FAMILY_DEFAULTS)
    on_reach: str = "stay"                # default --on-reach (config.FAMILY_DEFAULTS; measured on Navix)
    ucgr_subset: int = 16                 # default --ucgr-subset (config.FAMILY_DEFAULTS; measured per family)
    layout: Any = None                    # a maze Layout, or a callable returning one (None: none)
    needs_maze: bool = False              # built from the user's --maze file
    listed: bool = True                   # a line of its own in `ucgr envs` (else one among "other sizes")
    packages_family: Optional[str] = None  # deps.FAMILY_PACKAGES entry checked before building
    extra: dict = field(default_factory=dict)

    def default_episode_length(self) -> Optional[int]:
        n = self.episode_length
        return int(n()) if callable(n) else n

    def maze_layout(self):
        return self.layout() if callable(self.layout) else self.layout

    def eval_text(self) -> Optional[str]:
        """'easy (n goals), hard (m goals)', or the one-set sentence; None where unknown before building."""
        if self.same_eval_sets:
            return "easy = hard (the same 1 goal: a state that solves the task)"
        lay = self.maze_layout()
        if lay is None:
            return None
        return f"easy ({len(lay.easy)} goals), hard ({len(lay.hard)} goals)"


_REGISTRY: dict[str, TaskSpec] = {}
_LOADERS: list[Callable[[], None]] = []     # families registered on first look-up (their names need a module)


def register(spec: TaskSpec, *, replace: bool = False) -> TaskSpec:
    """Add ``spec`` to the registry (``replace``: over a task of the same name)."""
    if spec.name in _REGISTRY and not replace:
        raise ValueError(f"task {spec.name!r} is registered already")
    if not spec.goal_spaces or any(g not in GOAL_SPACES for g in spec.goal_spaces):
        raise ValueError(f"task {spec.name!r}: goal spaces must be among {GOAL_SPACES}, got {spec.goal_spaces}")
    _REGISTRY[spec.name] = spec
    return spec


def unregister(name: str) -> None:
    _REGISTRY.pop(name, None)


def _load():
    while _LOADERS:
        _LOADERS.pop(0)()


def find(name: str) -> Optional[TaskSpec]:
    """The spec of task ``name``, or None."""
    if name not in _REGISTRY:
        _load()
    return _REGISTRY.get(name)


def known(name: str) -> bool:
    return find(name) is not None


def get(name: str) -> TaskSpec:
    """The spec of task ``name``; ConfigError (with a suggestion) if there is none."""
    spec = find(name)
    if spec is None:
        listed = names(listed_only=True)
        raise ConfigError(f"unknown task '{name}'{closest(name, listed)}; tasks: {', '.join(listed)}")
    return spec


def specs(listed_only: bool = False) -> list[TaskSpec]:
    """Every registered spec, in registration order (``listed_only``: those with a line in ``ucgr envs``)."""
    _load()
    return [s for s in _REGISTRY.values() if s.listed or not listed_only]


def names(listed_only: bool = False) -> list[str]:
    """Every task name (``listed_only``: those with a line of their own in ``ucgr envs``; these need
    no look-up of the families registered lazily)."""
    if listed_only:
        return [s.name for s in _REGISTRY.values() if s.listed]
    return [s.name for s in specs()]


def family(env: str) -> str:
    """The family of task ``env``: its spec's, else the part of the name before '-'."""
    spec = find(env)
    return spec.family if spec is not None else env.partition("-")[0]


def families() -> dict[str, TaskSpec]:
    """Family -> its first registered task (the names registered on first look-up add no family)."""
    out = {}
    for s in list(_REGISTRY.values()):
        out.setdefault(s.family, s)
    return out


def is_discrete(env: str) -> bool:
    spec = find(env)
    return bool(spec and spec.discrete)


def same_eval_sets(env: str) -> bool:
    """Whether task ``env``'s easy and hard evaluation sets are one set (False for an unknown name)."""
    spec = find(env)
    return bool(spec and spec.same_eval_sets)


def distance_unit(env: str) -> str:
    spec = find(env)
    return spec.distance_unit if spec is not None else "maze cells"


def check(env: str, goal: str, maze: Optional[str] = None, sa_encoder: Optional[str] = None,
          eval_policy: Optional[str] = None, layout_seed: int = 0,
          navix_goal: str = NAVIX_GOALS[0], navix_goal_input: str = NAVIX_GOAL_INPUTS[0]) -> TaskSpec:
    """Raise ConfigError if the task, its goal space or its maze file is unusable (nothing is built)."""
    spec = get(env)
    if goal not in spec.goal_spaces:
        raise ConfigError(f"task {env} has no goal space '{goal}'; it has: {', '.join(spec.goal_spaces)}")
    if spec.needs_maze:
        if not maze:
            raise ConfigError(f"{env} needs --maze FILE (a text grid of #, R, G and .)")
        if not os.path.isfile(maze):
            raise ConfigError(f"maze file not found: {maze}")
        from ucgr.envs.layouts import LayoutError, load_layout

        try:
            load_layout(maze)
        except LayoutError as e:
            raise ConfigError(f"bad maze {maze}: {e}") from None
    elif maze:
        own = [s.name for s in _REGISTRY.values() if s.needs_maze]
        raise ConfigError(f"--maze is only for {', '.join(own)} (got env {env})")
    if layout_seed and spec.family != "navix":
        raise ConfigError(f"--layout-seed is only for Navix tasks ({env} has one layout; a maze of your own: --maze)")
    for flag, value, default in (("--navix-goal", navix_goal, NAVIX_GOALS[0]),
                                 ("--navix-goal-input", navix_goal_input, NAVIX_GOAL_INPUTS[0])):
        if value != default and (spec.family != "navix" or goal != "substate"):
            raise ConfigError(f"{flag} {value} is only for Navix sub-state goals (got {env}, goal {goal})")
    if spec.packages_family:
        from ucgr.deps import check_family

        check_family(spec.packages_family)
    if not spec.discrete:
        for flag, used in (("--sa-encoder heads", sa_encoder == "heads"),
                           ("--eval-policy critic", eval_policy == "critic")):
            if used:
                raise ConfigError(f"{flag} needs a finite action set; {env} has continuous actions")
    return spec


def build(name: str, goal: str = "substate", *, maze: Optional[str] = None, success_radius: float = 0.25,
          episode_length: int = 0, navix_obs: str = "compact", pipeline: str = "spring", layout_seed: int = 0,
          navix_goal: str = NAVIX_GOALS[0], navix_goal_input: str = NAVIX_GOAL_INPUTS[0]):
    """Build task ``name`` (checked first). ``episode_length=0`` keeps the task's own default."""
    spec = check(name, goal, maze, layout_seed=layout_seed, navix_goal=navix_goal, navix_goal_input=navix_goal_input)
    return spec.build(spec, goal, maze=maze, success_radius=success_radius, episode_length=episode_length or None,
                      navix_obs=navix_obs, pipeline=pipeline, layout_seed=layout_seed, navix_goal=navix_goal,
                      navix_goal_input=navix_goal_input)


# ------------------------------------------------------------------------------------------------
# The built-in tasks

def _builtin_layout(variant):
    def layout():
        from ucgr.envs.layouts import BUILTIN

        return BUILTIN[variant]
    return layout


def point_maze_builder(layout=None):
    """A builder of the point mass on ``layout`` (a Layout, a callable returning one, or None: the
    --maze file)."""
    def build(spec, goal, *, maze=None, success_radius=0.25, episode_length=None, **_):
        from ucgr.envs.layouts import load_layout
        from ucgr.envs.point_maze import make_point_maze

        lay = load_layout(maze) if layout is None else (layout() if callable(layout) else layout)
        return make_point_maze(lay, goal=goal, success_radius=success_radius, episode_length=episode_length,
                               name=spec.name)
    return build


def point_maze_episode_length(layout):
    def n():
        from ucgr.envs.point_maze import default_episode_length

        return default_episode_length(layout() if callable(layout) else layout)
    return n


def point_maze_spec(name: str, layout, description: str, **kw) -> TaskSpec:
    """The spec of a point-mass task on ``layout`` (a Layout or a callable returning one)."""
    return TaskSpec(name=name, family="pointmaze", description=description, build=point_maze_builder(layout),
                    episode_length=point_maze_episode_length(layout), layout=layout, **kw)


def _ant_builder(variant):
    def build(spec, goal, *, episode_length=None, pipeline="spring", **_):
        from ucgr.envs.ant_maze import make_ant_maze
        from ucgr.envs.layouts import BUILTIN

        return make_ant_maze(BUILTIN[variant], goal=goal, episode_length=episode_length, pipeline=pipeline,
                             name=spec.name)
    return build


def _ant_episode_length():
    from ucgr.envs.ant_maze import EPISODE_LENGTH

    return EPISODE_LENGTH


def _navix_build(spec, goal, *, episode_length=None, navix_obs="compact", layout_seed=0,
                 navix_goal=NAVIX_GOALS[0], navix_goal_input=NAVIX_GOAL_INPUTS[0], **_):
    from ucgr.envs.navix import make_navix

    try:
        return make_navix(spec.name, goal=goal, episode_length=episode_length, obs_coding=navix_obs,
                          layout_seed=layout_seed, goal_fields=navix_goal, goal_input=navix_goal_input)
    except ValueError as e:   # e.g. a layout whose start and goal coincide
        raise ConfigError(str(e)) from None


def _navix_episode_length(name):
    def n():
        from ucgr.envs.navix.registry import default_episode_length

        return default_episode_length(name)
    return n


def navix_spec(name: str, description: str, listed: bool = True) -> TaskSpec:
    return TaskSpec(name=name, family="navix", description=description, build=_navix_build, discrete=True,
                    episode_length=_navix_episode_length(name), same_eval_sets=True,
                    distance_unit="grid cells, Manhattan", num_envs=64, updates_per_round=64, on_reach="next",
                    ucgr_subset=64, listed=listed, packages_family="navix")


_MAZES = {"u": "U", "big": "Big", "hardest": "Hardest"}
for _k, _v in _MAZES.items():
    register(point_maze_spec(f"pointmaze-{_k}", _builtin_layout(_k), f"point mass in the {_v} maze"))
register(TaskSpec(name="pointmaze-custom", family="pointmaze", description="point mass in your own layout (--maze FILE)",
                  build=point_maze_builder(None), needs_maze=True))
# The Brax ant (ucgr.envs.ant_maze); Brax is imported only when one of these is built.
for _k, _v in _MAZES.items():
    register(TaskSpec(name=f"antmaze-{_k}", family="antmaze", description=f"Brax ant in the {_v} maze (4 m cells)",
                      build=_ant_builder(_k), episode_length=_ant_episode_length, layout=_builtin_layout(_k),
                      distance_unit="m", updates_per_round=256, packages_family="antmaze"))
# Navix gridworlds (ucgr.envs.navix): the five of the paper here; every other size
# (navix-empty-16x16, navix-doorkey-5x5, navix-keycorridor-s6r3, ...) on first look-up, from
# ucgr.envs.navix.registry.
for _n, _d in (("navix-empty", "Navix empty 8x8 room: reach the goal tile"),
               ("navix-fourrooms", "Navix FourRooms 19x19: reach the goal tile"),
               ("navix-doorkey", "Navix DoorKey 8x8: fetch the key, open the door, reach the goal"),
               ("navix-keycorridor-s3r2", "Navix KeyCorridor S3R2: key, locked door, pick up the ball"),
               ("navix-keycorridor-s3r3", "Navix KeyCorridor S3R3: key, locked door, pick up the ball")):
    register(navix_spec(_n, _d))


def _load_navix_sizes():
    from ucgr.envs.navix import registry as navix_registry

    for n in navix_registry.names():
        if n not in _REGISTRY:
            register(navix_spec(n, navix_registry.description(n), listed=False))


_LOADERS.append(_load_navix_sizes)

__all__ = ["TaskSpec", "GOAL_SPACES", "NAVIX_OBS", "NAVIX_GOALS", "NAVIX_GOAL_INPUTS", "ANT_PIPELINES",
           "register", "unregister", "find", "known",
           "get", "specs", "names", "family", "families", "is_discrete", "same_eval_sets", "distance_unit",
           "check", "build", "point_maze_spec", "point_maze_builder", "navix_spec"]

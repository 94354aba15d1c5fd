"""The task registry: one :class:`~ucgr.envs.spec.TaskSpec` per task.

Everything the rest of ucgr needs to know about a task without building it lives in its spec: its
family, goal spaces, whether its actions are discrete, its default episode length, whether its easy
and hard evaluation sets are one set, the unit of its distance, a one-line description and the
function that builds it. ``ucgr envs``, validation (``ucgr.config.validate``), sweeps and plots ask
the spec, so registering a task (:func:`register`) is all it takes for them to know it. The
built-in tasks are the catalogue's (:mod:`ucgr.envs.catalogue`), registered on first use.

This module imports nothing heavy: no JAX, Brax or Navix (each builder imports its family's module
when it is called).
"""

from __future__ import annotations

import os
from typing import Callable, Optional

from ucgr.envs import catalogue
from ucgr.envs.deps import check_family
from ucgr.errors import ConfigError, closest
from ucgr.envs.spec import (ANT_PIPELINES, GOAL_SPACES, NAVIX_GOAL_INPUTS, NAVIX_GOALS,  # noqa: F401 (the
                           NAVIX_LAYOUTS, NAVIX_OBS, TaskOptions, TaskSpec)                # choices)

_REGISTRY: dict[str, TaskSpec] = {}
_LOADERS: list[Callable[[], None]] = []     # families registered on first look-up (their names need a module)
_BUILTIN: list = []                         # [True] once the catalogue is registered


def _builtin():
    """Register the catalogue's tasks, once, on first use (a user's spec registered first keeps its
    name's place only with ``replace``)."""
    if _BUILTIN:
        return
    _BUILTIN.append(True)
    for spec in catalogue.builtin():
        _REGISTRY.setdefault(spec.name, spec)
    _LOADERS.append(lambda: [register(s) for s in catalogue.navix_sizes(_REGISTRY)])


def register(spec: TaskSpec, *, replace: bool = False) -> TaskSpec:
    """Add ``spec`` to the registry (``replace``: over a task of the same name)."""
    _builtin()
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
    _builtin()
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
    _builtin()
    if listed_only:
        return [s.name for s in _REGISTRY.values() if s.listed]
    return [s.name for s in specs()]


def family(env: str) -> str:
    """The family of task ``env``: its spec's, else the part of the name before '-'."""
    spec = find(env)
    return spec.family if spec is not None else env.partition("-")[0]


def families() -> dict[str, TaskSpec]:
    """Family -> its first registered task (the names registered on first look-up add no family)."""
    _builtin()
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


def check(env: str, goal: str, options: Optional[TaskOptions] = None, sa_encoder: Optional[str] = None,
          eval_policy: Optional[str] = None) -> TaskSpec:
    """Raise ConfigError if the task, its goal space or one of its ``options`` is unusable (nothing is
    built)."""
    o = options or TaskOptions()
    maze, layout_seed, navix_goal, navix_goal_input = o.maze, o.layout_seed, o.navix_goal, o.navix_goal_input
    spec = get(env)
    if goal not in spec.goal_spaces:
        raise ConfigError(f"task {env} has no goal space '{goal}'; it has: {', '.join(spec.goal_spaces)}")
    if spec.needs_maze:
        if not maze:
            raise ConfigError(f"{env} needs --maze FILE (a text grid of #, R, G and .)")
        if not os.path.isfile(maze):
            raise ConfigError(f"maze file not found: {maze}")
        if spec.check_maze is not None:
            spec.check_maze(maze)
    elif maze:
        own = [s.name for s in _REGISTRY.values() if s.needs_maze]
        raise ConfigError(f"--maze is only for {', '.join(own)} (got env {env})")
    if layout_seed and spec.family != "navix":
        raise ConfigError(f"--layout-seed is only for Navix tasks ({env} has one layout; a maze of your own: --maze)")
    _check_layouts(spec, o, goal)
    for flag, value, default in (("--navix-goal", navix_goal, NAVIX_GOALS[0]),
                                 ("--navix-goal-input", navix_goal_input, NAVIX_GOAL_INPUTS[0])):
        if value is not None and value != default and (spec.family != "navix" or goal != "substate"):
            raise ConfigError(f"{flag} {value} is only for Navix sub-state goals (got {env}, goal {goal})")
    if spec.packages_family:
        check_family(spec.packages_family)
    if not spec.discrete:
        for flag, used in (("--sa-encoder heads", sa_encoder == "heads"),
                           ("--eval-policy critic", eval_policy == "critic")):
            if used:
                raise ConfigError(f"{flag} needs a finite action set; {env} has continuous actions")
    return spec


def _check_layouts(spec: TaskSpec, o: TaskOptions, goal: str) -> None:
    """--navix-layouts: a known value, only for Navix tasks; with drawn layouts, no --layout-seed
    (it picks the one draw of ``fixed``) and a network input that sees the map."""
    if o.navix_layouts is not None and o.navix_layouts not in NAVIX_LAYOUTS:
        raise ConfigError(f"navix_layouts must be one of {', '.join(NAVIX_LAYOUTS)}; got '{o.navix_layouts}'")
    if spec.family != "navix":
        if o.navix_layouts is not None:
            raise ConfigError(f"--navix-layouts is only for Navix tasks (got env {spec.name})")
        return
    if (o.navix_layouts or NAVIX_LAYOUTS[0]) == "random" and spec.drawn_layouts:
        if o.layout_seed:
            raise ConfigError(f"--layout-seed picks the one layout of --navix-layouts fixed; with random, "
                              f"every reset of {spec.name} draws its own")
        if o.navix_obs == "compact":
            raise ConfigError("--navix-obs compact leaves the walls out, so it codes one fixed map; with "
                              "--navix-layouts random use " + ", ".join(o for o in NAVIX_OBS if o != "compact"))


def options_for(name: str, goal: str = "substate", options: Optional[TaskOptions] = None) -> TaskOptions:
    """``options`` with the settings left unset at their value for task ``name`` and ``goal``
    (``TaskOptions.for_task``): what its builder gets."""
    return (options or TaskOptions()).for_task(get(name), goal)


def build(name: str, goal: str = "substate", options: Optional[TaskOptions] = None, **kw):
    """Build task ``name`` (checked first) with ``options`` (or the ``TaskOptions`` fields as keywords);
    the options left unset take their value for the task (``options_for``)."""
    options = options or TaskOptions(**kw)
    spec = check(name, goal, options)
    return spec.build(spec, goal, **options_for(name, goal, options).builder_kwargs())


__all__ = ["TaskSpec", "TaskOptions", "GOAL_SPACES", "NAVIX_OBS", "NAVIX_GOALS", "NAVIX_GOAL_INPUTS", "NAVIX_LAYOUTS",
           "ANT_PIPELINES", "register", "unregister", "find", "known", "get", "specs", "names", "family", "families", "is_discrete",
           "same_eval_sets", "distance_unit", "check", "options_for", "build"]

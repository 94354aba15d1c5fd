"""What is known of a task before it is built: its spec, the options a build takes, and the choices
of those options. The ground floor under the registry (:mod:`ucgr.envs.registry`), the tasks themselves
(:mod:`ucgr.envs`) and the settings (:mod:`ucgr.config`): it imports nothing of ucgr.

Adding a task option: a field of :class:`TaskOptions` (and its check in ``tasks.check``), the
builder that reads it, and the setting of the same name in ``ucgr.config`` (its CLI help).
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields, replace
from typing import Any, Callable, Optional, Union

GOAL_SPACES = ("substate", "full")
#: Navix network input codings (``ucgr.envs.navix.features``)
NAVIX_OBS = ("onehot", "onehot+player", "cells", "view", "cells+view", "compact", "scaled")
#: Navix substate goal fields (``ucgr.envs.navix.task``): with or without each door's open flag
NAVIX_GOALS = ("cell+held+doors", "cell+held")
#: Navix layouts: a new draw at every reset, as Navix draws them, or the one draw of ``layout_seed``
NAVIX_LAYOUTS = ("random", "fixed")
#: How the networks see a Navix substate goal: its numbers as they are, the cell one-hot, or both
NAVIX_GOAL_INPUTS = ("raw", "onehot", "onehot+raw")
#: Brax physics pipelines of the ant (``ucgr.envs.ant_maze``)
ANT_PIPELINES = ("mjx", "generalized", "positional", "spring")


@dataclass(frozen=True)
class TaskSpec:
    """What ucgr knows about a task before building it.

    ``build(spec, goal, **options)`` returns the :class:`~ucgr.envs.base.Task`; the options are the
    fields of :class:`TaskOptions` (``episode_length`` None: the task's default; a builder ignores
    those that do not concern it). ``episode_length`` and ``layout`` may be callables, evaluated only when asked (they may import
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
    drawn_layouts: bool = False           # Navix: its reset draws a layout (all but Empty, one fixed map)
    distance_unit: str = "maze cells"
    updates_per_round: int = 16           # default --updates-per-round (config.FAMILY_DEFAULTS)
    num_envs: int = 256                   # default --num-envs (config.FAMILY_DEFAULTS)
    on_reach: str = "stay"                # default --on-reach (config.FAMILY_DEFAULTS; measured on Navix)
    ucgr_subset: int = 16                 # default --ucgr-subset (config.FAMILY_DEFAULTS; measured per family)
    layout: Any = None                    # a maze Layout, or a callable returning one (None: none)
    needs_maze: bool = False              # built from the user's --maze file
    check_maze: Optional[Callable[[str], None]] = None   # raises ConfigError for an unusable --maze file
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
            return "easy = hard (1 goal, one per episode where layouts are drawn: a state that solves the task)"
        lay = self.maze_layout()
        if lay is None:
            return None
        return f"easy ({len(lay.easy)} goals), hard ({len(lay.hard)} goals)"


#: Navix options whose default depends on whether the task's layout is drawn at every reset:
#: (one fixed map, a new map every episode). The compact input leaves the walls out, which only a
#: fixed map allows; door flags do not carry across layouts. The drawn-map input's measurement is in
#: docs/navix.md, "Layouts".
NAVIX_LAYOUT_DEFAULTS = {"navix_obs": ("compact", "view"), "navix_goal": (NAVIX_GOALS[0], NAVIX_GOALS[1])}


@dataclass(frozen=True)
class TaskOptions:
    """How to build a task, beside its name and goal space: one value handed from the settings to
    the registry's check and to the task's builder."""

    maze: Optional[str] = None            # pointmaze-custom: the layout file
    success_radius: float = 0.25          # point maze: success within this many cells
    episode_length: int = 0               # 0: the task's own default
    navix_obs: Optional[str] = None       # Navix network input (None: by navix_layouts, NAVIX_LAYOUT_DEFAULTS)
    pipeline: str = "spring"              # the ant's Brax pipeline
    layout_seed: int = 0                  # Navix: the one fixed layout
    navix_goal: Optional[str] = None      # Navix sub-state goal fields (None: by navix_layouts)
    navix_goal_input: str = NAVIX_GOAL_INPUTS[0]   # how the networks see a Navix sub-state goal
    navix_layouts: Optional[str] = None   # Navix: a draw per reset or one fixed draw (None: random)

    @classmethod
    def of(cls, settings) -> "TaskOptions":
        """The options of anything with these attributes (a Config)."""
        return cls(**{f.name: getattr(settings, f.name) for f in fields(cls) if hasattr(settings, f.name)})

    def for_task(self, spec: TaskSpec, goal: str = "substate") -> "TaskOptions":
        """These options with the Navix ones left unset (None) at their value for task ``spec`` and
        ``goal``: ``navix_layouts`` random; ``NAVIX_LAYOUT_DEFAULTS`` by whether the layouts the task
        runs on are drawn (random, and a task whose reset draws one); the fixed-map values for every
        other task, as before these settings depended on the layouts."""
        navix = spec.family == "navix"
        layouts = self.navix_layouts or (NAVIX_LAYOUTS[0] if navix else None)
        drawn = navix and layouts == "random" and spec.drawn_layouts
        kw = {"navix_layouts": layouts}
        for name, (fixed, drawn_value) in NAVIX_LAYOUT_DEFAULTS.items():
            # a full goal keeps the fixed-map field value: --navix-goal is refused beside it
            use = drawn_value if drawn and not (name == "navix_goal" and goal != "substate") else fixed
            kw[name] = getattr(self, name) or use
        return replace(self, **kw)

    def builder_kwargs(self) -> dict:
        """As a builder takes them (``episode_length`` None: the task's default)."""
        d = {f.name: getattr(self, f.name) for f in fields(self)}
        d["episode_length"] = self.episode_length or None
        return d


__all__ = ["GOAL_SPACES", "NAVIX_OBS", "NAVIX_GOALS", "NAVIX_GOAL_INPUTS", "NAVIX_LAYOUTS", "NAVIX_LAYOUT_DEFAULTS",
           "ANT_PIPELINES", "TaskSpec", "TaskOptions"]

"""Tasks by name: ``make(name, goal=...)`` builds a task; ``check_task`` validates without building.

The names, and what is known of each task before it is built, are the registry's
(:mod:`ucgr.tasks`); this package holds the tasks themselves. Nothing here imports ``ucgr.config``.
"""

from __future__ import annotations

from collections.abc import Mapping

from ucgr import tasks as _registry
from ucgr.envs.base import Task
from ucgr.errors import ConfigError
from ucgr.tasks import GOAL_SPACES, TaskSpec, register


class _TaskTable(Mapping):
    """``TASKS``: name -> (description, goal spaces) of every task ``ucgr envs`` lists, read from the
    registry (so a task registered later is in it too)."""

    def _specs(self):
        return {n: _registry.find(n) for n in _registry.names(listed_only=True)}

    def __getitem__(self, name):
        s = self._specs()[name]
        return (s.description, s.goal_spaces)

    def __iter__(self):
        return iter(self._specs())

    def __len__(self):
        return len(self._specs())


TASKS = _TaskTable()


def _navix_known(name: str) -> bool:
    spec = _registry.find(name)
    return bool(spec and spec.family == "navix")


def check_task(cfg) -> None:
    """Raise ConfigError if the task, its goal space or its maze file is unusable (``cfg``: anything
    with ``env``, ``goal``, ``maze`` and optionally ``sa_encoder``, ``eval_policy``)."""
    _registry.check(cfg.env, cfg.goal, getattr(cfg, "maze", None), getattr(cfg, "sa_encoder", None),
                    getattr(cfg, "eval_policy", None))


def make(name: str, goal: str = "substate", *, maze: str | None = None, success_radius: float = 0.25,
         episode_length: int = 0, navix_obs: str = "compact", pipeline: str = "spring", layout_seed: int = 0,
         navix_goal: str = _registry.NAVIX_GOALS[0], navix_goal_input: str = _registry.NAVIX_GOAL_INPUTS[0]) -> Task:
    """Build a task by name. ``episode_length=0`` keeps the task's own default."""
    return _registry.build(name, goal, maze=maze, success_radius=success_radius, episode_length=episode_length,
                           navix_obs=navix_obs, pipeline=pipeline, layout_seed=layout_seed, navix_goal=navix_goal,
                           navix_goal_input=navix_goal_input)


def from_config(cfg) -> Task:
    return make(cfg.env, cfg.goal, maze=cfg.maze, success_radius=cfg.success_radius,
                episode_length=cfg.episode_length, navix_obs=cfg.navix_obs, pipeline=cfg.pipeline,
                layout_seed=cfg.layout_seed, navix_goal=cfg.navix_goal, navix_goal_input=cfg.navix_goal_input)


__all__ = ["Task", "TaskSpec", "TASKS", "GOAL_SPACES", "ConfigError", "register", "make", "from_config", "check_task"]

"""Tasks by name: ``make(name, goal=...)`` builds a task; ``check_task`` validates without building.

The names, and what is known of each task before it is built, are the registry's
(:mod:`ucgr.envs.registry`); this package holds the tasks themselves. Nothing here imports ``ucgr.config``.
"""

from __future__ import annotations

from collections.abc import Mapping

from ucgr.envs import registry as _registry
from ucgr.envs.base import Task
from ucgr.errors import ConfigError
from ucgr.envs.registry import register
from ucgr.envs.spec import GOAL_SPACES, TaskOptions, TaskSpec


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
    """Raise ConfigError if the task, its goal space or one of its options is unusable (``cfg``: anything
    with ``env``, ``goal`` and the ``TaskOptions`` fields it sets, optionally ``sa_encoder``, ``eval_policy``)."""
    _registry.check(cfg.env, cfg.goal, TaskOptions.of(cfg), getattr(cfg, "sa_encoder", None),
                    getattr(cfg, "eval_policy", None))


def make(name: str, goal: str = "substate", **options) -> Task:
    """Build a task by name; ``options`` are ``TaskOptions`` fields (``episode_length=0``: the task's own)."""
    return _registry.build(name, goal, TaskOptions(**options))


def from_config(cfg) -> Task:
    return _registry.build(cfg.env, cfg.goal, TaskOptions.of(cfg))


__all__ = ["Task", "TaskSpec", "TaskOptions", "TASKS", "GOAL_SPACES", "ConfigError", "register", "make", "from_config", "check_task"]

"""Task registry: ``make(name, goal=...)`` builds a task; ``check_task`` validates without building."""

from __future__ import annotations

import os

from ucgr.config import ConfigError, GOAL_SPACES, closest, family
from ucgr.envs.base import Task

# name -> (description, goal spaces)
_MAZES = {"u": "U", "big": "Big", "hardest": "Hardest"}
TASKS = {f"pointmaze-{k}": (f"point mass in the {v} maze", GOAL_SPACES) for k, v in _MAZES.items()}
TASKS["pointmaze-custom"] = ("point mass in your own layout (--maze FILE)", GOAL_SPACES)
# The Brax ant (ucgr.envs.ant_maze); Brax is imported only when one of these is built.
TASKS.update({f"antmaze-{k}": (f"Brax ant in the {v} maze (4 m cells)", GOAL_SPACES) for k, v in _MAZES.items()})
# Navix gridworlds (ucgr.envs.navix); other sizes (navix-empty-16x16, navix-doorkey-5x5,
# navix-keycorridor-s6r3, ...) are accepted too: see navix.names().
TASKS["navix-empty"] = ("Navix empty 8x8 room: reach the goal tile", GOAL_SPACES)
TASKS["navix-fourrooms"] = ("Navix FourRooms 19x19: reach the goal tile", GOAL_SPACES)
TASKS["navix-doorkey"] = ("Navix DoorKey 8x8: fetch the key, open the door, reach the goal", GOAL_SPACES)
TASKS["navix-keycorridor-s3r2"] = ("Navix KeyCorridor S3R2: key, locked door, pick up the ball", GOAL_SPACES)
TASKS["navix-keycorridor-s3r3"] = ("Navix KeyCorridor S3R3: key, locked door, pick up the ball", GOAL_SPACES)


def _navix_known(name: str) -> bool:
    from ucgr.envs import navix  # cheap: Navix itself is imported only when a task is built

    return navix.known(name)


def check_task(cfg) -> None:
    """Raise ConfigError if the task, its goal space or its maze file is unusable."""
    if cfg.env not in TASKS and not _navix_known(cfg.env):
        raise ConfigError(f"unknown task '{cfg.env}'{closest(cfg.env, TASKS)}; tasks: {', '.join(TASKS)}")
    spaces = TASKS[cfg.env][1] if cfg.env in TASKS else GOAL_SPACES
    if cfg.goal not in spaces:
        raise ConfigError(f"task {cfg.env} has no goal space '{cfg.goal}'; it has: {', '.join(spaces)}")
    if cfg.env == "pointmaze-custom":
        if not cfg.maze:
            raise ConfigError("pointmaze-custom needs --maze FILE (a text grid of #, R, G and .)")
        if not os.path.isfile(cfg.maze):
            raise ConfigError(f"maze file not found: {cfg.maze}")
        from ucgr.envs.layouts import LayoutError, load_layout

        try:
            load_layout(cfg.maze)
        except LayoutError as e:
            raise ConfigError(f"bad maze {cfg.maze}: {e}") from None
    elif cfg.maze:
        raise ConfigError(f"--maze is only for pointmaze-custom (got env {cfg.env})")
    from ucgr.deps import FAMILY_PACKAGES, check_family

    if family(cfg.env) in FAMILY_PACKAGES:
        check_family(family(cfg.env))
    if not _navix_known(cfg.env):
        for flag, used in (("--sa-encoder heads", cfg.sa_encoder == "heads"),
                           ("--eval-policy critic", cfg.eval_policy == "critic")):
            if used:
                raise ConfigError(f"{flag} needs a finite action set; {cfg.env} has continuous actions")


def make(name: str, goal: str = "substate", *, maze: str | None = None, success_radius: float = 0.25,
         episode_length: int = 0, navix_obs: str = "compact", pipeline: str = "spring") -> Task:
    """Build a task by name. ``episode_length=0`` keeps the task's own default."""
    from ucgr.config import Config

    check_task(Config(env=name, goal=goal, maze=maze))
    from ucgr.envs.layouts import BUILTIN, load_layout
    from ucgr.envs.point_maze import make_point_maze

    family, _, variant = name.partition("-")
    if family == "pointmaze":
        layout = load_layout(maze) if variant == "custom" else BUILTIN[variant]
        return make_point_maze(layout, goal=goal, success_radius=success_radius,
                               episode_length=episode_length or None, name=name)
    if family == "antmaze":
        from ucgr.envs.ant_maze import make_ant_maze

        return make_ant_maze(BUILTIN[variant], goal=goal, episode_length=episode_length or None,
                             pipeline=pipeline, name=name)
    if family == "navix":
        from ucgr.envs.navix import make_navix

        return make_navix(name, goal=goal, episode_length=episode_length or None, obs_coding=navix_obs)
    raise ConfigError(f"unknown task '{name}'")


def from_config(cfg) -> Task:
    return make(cfg.env, cfg.goal, maze=cfg.maze, success_radius=cfg.success_radius,
                episode_length=cfg.episode_length, navix_obs=cfg.navix_obs, pipeline=cfg.pipeline)


__all__ = ["Task", "TASKS", "make", "from_config", "check_task"]

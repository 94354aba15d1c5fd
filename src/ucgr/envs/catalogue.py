"""The built-in tasks, as specs for the registry (:mod:`ucgr.envs.registry`, which loads them on first use).

Each builder imports its family's module only when it is called, so listing or checking a task
imports no JAX, Brax or Navix: those imports sit inside the builders on purpose.
"""

from __future__ import annotations

from ucgr.envs import layouts
from ucgr.envs.navix import registry as navix_registry
from ucgr.envs.spec import TaskSpec
from ucgr.errors import ConfigError

def _builtin_layout(variant):
    def layout():
        return layouts.BUILTIN[variant]
    return layout


def _check_maze(path: str) -> None:
    """A --maze file that parses as a layout, or a one-line ConfigError (nothing is built)."""
    try:
        layouts.load_layout(path)
    except layouts.LayoutError as e:
        raise ConfigError(f"bad maze {path}: {e}") from None


def point_maze_builder(layout=None):
    """A builder of the point mass on ``layout`` (a Layout, a callable returning one, or None: the
    --maze file)."""
    def build(spec, goal, *, maze=None, success_radius=0.25, episode_length=None, **_):
        from ucgr.envs.point_maze import make_point_maze   # JAX, off the path of listing and checking

        lay = layouts.load_layout(maze) if layout is None else (layout() if callable(layout) else layout)
        return make_point_maze(lay, goal=goal, success_radius=success_radius, episode_length=episode_length,
                               name=spec.name)
    return build


def point_maze_episode_length(layout):
    def n():
        from ucgr.envs.point_maze import default_episode_length   # JAX, as above

        return default_episode_length(layout() if callable(layout) else layout)
    return n


def point_maze_spec(name: str, layout, description: str, **kw) -> TaskSpec:
    """The spec of a point-mass task on ``layout`` (a Layout or a callable returning one)."""
    return TaskSpec(name=name, family="pointmaze", description=description, build=point_maze_builder(layout),
                    episode_length=point_maze_episode_length(layout), layout=layout, **kw)


def _ant_builder(variant):
    def build(spec, goal, *, episode_length=None, pipeline="spring", **_):
        from ucgr.envs.ant_maze import make_ant_maze   # Brax, imported only when an ant is built

        return make_ant_maze(layouts.BUILTIN[variant], goal=goal, episode_length=episode_length, pipeline=pipeline,
                             name=spec.name)
    return build


def _ant_episode_length():
    from ucgr.envs.ant_maze import EPISODE_LENGTH   # Brax, as above

    return EPISODE_LENGTH


def _navix_build(spec, goal, *, episode_length=None, navix_obs="compact", layout_seed=0,
                 navix_goal="cell+held+doors", navix_goal_input="raw", navix_layouts="random", **_):
    from ucgr.envs.navix import task as navix_task   # Navix, imported only when a gridworld is built

    try:
        return navix_task.make_navix(spec.name, goal=goal, episode_length=episode_length, obs_coding=navix_obs,
                                     layout_seed=layout_seed, goal_fields=navix_goal, goal_input=navix_goal_input,
                                     layouts=navix_layouts)
    except ValueError as e:   # e.g. a layout whose start and goal coincide
        raise ConfigError(str(e)) from None


def _navix_episode_length(name):
    return lambda: navix_registry.default_episode_length(name)


def navix_spec(name: str, description: str, listed: bool = True) -> TaskSpec:
    return TaskSpec(name=name, family="navix", description=description, build=_navix_build, discrete=True,
                    episode_length=_navix_episode_length(name), same_eval_sets=True,
                    distance_unit="grid cells, Manhattan", num_envs=64, updates_per_round=64, on_reach="next",
                    ucgr_subset=64, listed=listed, packages_family="navix",
                    drawn_layouts=navix_registry.family(name) != "empty")


_MAZES = {"u": "U", "big": "Big", "hardest": "Hardest"}


def builtin() -> list[TaskSpec]:
    """The built-in tasks, in the order ``ucgr envs`` lists them: the point mass (pure JAX), the Brax
    ant (Brax imported only when one is built) and the five Navix gridworlds of the paper."""
    out = [point_maze_spec(f"pointmaze-{k}", _builtin_layout(k), f"point mass in the {v} maze") for k, v in _MAZES.items()]
    out.append(TaskSpec(name="pointmaze-custom", family="pointmaze", description="point mass in your own layout (--maze FILE)",
                        build=point_maze_builder(None), needs_maze=True, check_maze=_check_maze))
    out += [TaskSpec(name=f"antmaze-{k}", family="antmaze", description=f"Brax ant in the {v} maze (4 m cells)",
                     build=_ant_builder(k), episode_length=_ant_episode_length, layout=_builtin_layout(k),
                     distance_unit="m", updates_per_round=256, packages_family="antmaze") for k, v in _MAZES.items()]
    return out + [navix_spec(n, navix_registry.description(n)) for n in navix_registry.MAIN_TASKS]


def navix_sizes(known) -> list[TaskSpec]:
    """Every other Navix size (navix-empty-16x16, navix-doorkey-5x5, navix-keycorridor-s6r3, ...), from
    ucgr.envs.navix.registry: looked up on the first name the registry does not know."""
    return [navix_spec(n, navix_registry.description(n), listed=False) for n in navix_registry.names() if n not in known]



__all__ = ["builtin", "navix_sizes", "point_maze_spec", "point_maze_builder", "navix_spec"]

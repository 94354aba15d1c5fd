"""Navix gridworlds (MiniGrid in JAX) as :class:`~ucgr.envs.base.Task` objects.

MiniGrid's actions and rules where Navix 0.7.4 departs from them, no termination, goals decoded from
the symbolic grid, and a scripted solution that defines the evaluation goal. The design (tasks,
patches, observation, goal spaces, success) is in docs/navix.md.

Modules: ``registry`` (task names, written once, and the shared symbols; imports no JAX, so the
task list is cheap), ``dynamics`` (observation and patched step), ``planner`` (scripted solutions),
``build`` (build, replay, self-check of a layout), ``features`` (goal decoding, network input
codings), ``task`` (``make_navix``). The package itself imports none of them.
"""

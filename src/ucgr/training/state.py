"""The training loop's state: what ``lax.scan`` carries from round to round (``Carry``), the record
of each episode on a drawn layout (``Episode``) and the state of one round's acting (``Acting``)."""

from __future__ import annotations

from typing import Any, NamedTuple

import jax

from ucgr.crl import buffer as replay
from ucgr.crl.learner import LearnerState
from ucgr.training.diagnostics import CmdLog


class Episode(NamedTuple):
    """Where each episode runs on a layout of its own (``Task.drawn``): what the loop keeps of it."""
    goal: jax.Array       # (E, D) its evaluation goal (Task.episode_goal of its start)
    start_xy: jax.Array   # (E, 2) its start, for the commanded goals' distance from it


class Carry(NamedTuple):
    learner: LearnerState
    env: Any              # batched env states (E,)
    t: jax.Array          # (E,) step within the episode
    ep_id: jax.Array      # (E,) episode counter per env
    goal: jax.Array       # (E, D) commanded goal
    reached: jax.Array    # (E,) bool: the commanded goal was achieved since it was commanded
    at_goal: jax.Array    # (E,) int32: steps spent at the commanded goal since it was commanded (Go-Explore)
    commands: jax.Array   # (2,) float32: commands ended and of them reached, over the whole run (MEGA's cut-off)
    first_found: jax.Array  # (G,) int32: env step at which each evaluation goal was first achieved (-1: not yet)
    buffer: replay.Buffer
    strat: Any            # goal-strategy state (a scored pool)
    key: jax.Array
    env_steps: jax.Array  # () int32 environment steps so far (all envs)
    visited: jax.Array    # (cells,) bool: goal cells some achieved goal has visited
    cmd: CmdLog
    stats: dict           # sums of update metrics since the last evaluation, and "n"
    episode: Any          # Episode of each env where layouts are drawn (Task.drawn), else None


class Acting(NamedTuple):
    """The state ``Trainer.rollout`` scans over its ``unroll_length`` steps: the carry's acting fields
    and what the round keeps of its own."""
    env: Any              # batched env states (E,)
    t: jax.Array          # (E,) step within the episode
    ep_id: jax.Array      # (E,) episode counter per env
    goal: jax.Array       # (E, D) commanded goal
    reached: jax.Array    # (E,) the commanded goal was achieved since it was commanded
    at_goal: jax.Array    # (E,) steps spent at the commanded goal since it was commanded
    consumed: jax.Array   # (E,) this round's proposal taken already (on_reach=next, once a round)
    took: jax.Array       # (E,) a new goal was commanded this round (the strategy's bookkeeping)
    visited: jax.Array    # (cells,) goal cells some achieved goal has visited
    cmd: CmdLog
    first_found: jax.Array  # (G,) env step at which each evaluation goal was first achieved
    steps: jax.Array      # () environment steps so far (all envs)
    episode: Any          # Episode of each env where layouts are drawn, else None

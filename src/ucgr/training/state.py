"""The training loop's state. ``State`` is what ``lax.scan`` carries from round to round: the
algorithm's ``Carry`` and, beside it, the ``Monitor`` that watches it (``ucgr.training.diagnostics``).
``Acting`` is what one round's rollout scans over: the carry's acting fields and the round's flags;
``Step`` is the record of one step of it, which the buffer stores and the monitor reads."""

from __future__ import annotations

from typing import Any, NamedTuple

import jax

from ucgr.crl import buffer as replay
from ucgr.crl.learner import LearnerState


class Carry(NamedTuple):
    """What decides the next action, goal or update."""
    learner: LearnerState
    env: Any              # batched env states (E,)
    t: jax.Array          # (E,) step within the episode
    ep_id: jax.Array      # (E,) episode counter per env
    goal: jax.Array       # (E, D) commanded goal
    reached: jax.Array    # (E,) bool: the commanded goal was achieved since it was commanded (on_reach)
    at_goal: jax.Array    # (E,) int32: steps spent at the commanded goal since it was commanded (Go-Explore)
    episode_goal: Any     # (E, D) each episode's evaluation goal where layouts are drawn (crl), else None
    commands: jax.Array   # (2,) float32: commands ended and of them reached, over the whole run (MEGA's cut-off)
    buffer: replay.Buffer
    strat: Any            # goal-strategy state (a scored pool)
    key: jax.Array
    env_steps: jax.Array  # () int32 environment steps so far (all envs)


class State(NamedTuple):
    carry: Carry
    monitor: Any          # ucgr.training.diagnostics.Monitor


# The carry's fields a rollout changes step by step; the rest are fixed for its length.
ACTING = ("env", "t", "ep_id", "goal", "reached", "at_goal", "episode_goal", "env_steps")


class Acting(NamedTuple):
    """The state ``Trainer.rollout`` scans over: the carry's ``ACTING`` fields and the round's flags."""
    env: Any
    t: jax.Array
    ep_id: jax.Array
    goal: jax.Array
    reached: jax.Array
    at_goal: jax.Array
    episode_goal: Any
    env_steps: jax.Array
    consumed: jax.Array   # (E,) this round's proposal taken already (on_reach=next, once a round)
    took: jax.Array       # (E,) a new goal was commanded this round (the strategy's bookkeeping)

    @classmethod
    def of(cls, c: Carry, consumed, took) -> "Acting":
        return cls(**{f: getattr(c, f) for f in ACTING}, consumed=consumed, took=took)

    def into(self, c: Carry) -> Carry:
        return c._replace(**{f: getattr(self, f) for f in ACTING})


class Step(NamedTuple):
    """One step of every env, as the loop took it: the buffer stores its first four fields; the
    monitor reads the rest (``diagnostics.Watch.observe``)."""
    obs: jax.Array        # (E, obs_dim) the observation acted on
    action: jax.Array     # (E,) or (E, A)
    next_goal: jax.Array  # (E, D) the goal achieved by the step
    ep_id: jax.Array      # (E,) the episode the step belongs to
    next_obs: jax.Array   # (E, obs_dim) the observation after the step (before any reset)
    env: Any              # env states after the step and any reset (the next step starts there)
    done: jax.Array       # (E,) the episode ended at this step (a fresh one starts)
    change: jax.Array     # (E,) a new goal was commanded (episode end, or on_reach=next)
    commanded: jax.Array  # (E, D) the goal commanded where ``change``
    at: jax.Array         # (E,) at the commanded goal after the step
    reached: jax.Array    # (E,) the commanded goal achieved before this step, since it was commanded
    episode_goal: Any     # (E, D) the evaluation goal of the episode the step belongs to (drawn), else None
    counted: jax.Array    # () float32: 1 in training, 0 in the random prefill

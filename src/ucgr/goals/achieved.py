"""achieved: the control for goal choice. Each environment starting an episode commands an achieved
goal drawn uniformly from the replay buffer: the curricula's source of goals with no score.

A curriculum that beats ``achieved`` gains from *which* achieved goal it picks; one that only beats
``crl`` may gain from commanding achieved goals at all. The pool is a fresh uniform sample of
``batch_size`` achieved goals each round, all scored equal, so each env's pick (a subset of one)
is uniform over the buffer.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from ucgr.crl import buffer as replay
from ucgr.goals.base import GoalStrategy, pooled


class Pool(NamedTuple):
    goals: jax.Array    # (K, D) achieved goals, uniform over the buffer
    scores: jax.Array   # (K,) all zero: no choice among them


def make(cfg, task, learner) -> GoalStrategy:
    k = cfg.batch_size

    def draw(buffer, key):
        return Pool(replay.sample_goals(buffer, key, k), jnp.zeros(k))

    def init(key, start_goals):
        return Pool(start_goals[jnp.arange(k) % start_goals.shape[0]], jnp.zeros(k))

    def refresh(state, ctx, key, round_index):
        return draw(ctx.buffer, key)

    def score(state, learner_state, goals):
        return jnp.zeros(goals.shape[0])    # every goal equal (pictures: a flat map)

    def warm(state, buffer, learner_state, key):
        return draw(buffer, key)

    return pooled("achieved", init, refresh, score, subset=1, warm=warm)

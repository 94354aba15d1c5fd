"""crl: the supervised baseline. Commands goals drawn uniformly from the task's desired set
(the evaluation set named by ``desired``), as the paper's CRL trains on the evaluation goals. On a
task that is a distribution of layouts (``Task.episode_goal``) the evaluation goal is each
episode's own, so each env commands its own episode's evaluation goal."""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from ucgr.goals.base import GoalStrategy, pooled


class Pool(NamedTuple):
    goals: jax.Array
    scores: jax.Array


# Width of the Gaussians drawn around desired goals in the pictures' heatmap (maze cells).
_PICTURE_SIGMA = 0.25


def make(cfg, task, learner) -> GoalStrategy:
    # On a distribution of layouts the set holds one draw's goal: it only draws the pictures.
    desired = jnp.asarray(task.eval_goals[cfg.desired], jnp.float32)

    def init(key, start_goals):
        return Pool(desired, jnp.zeros(desired.shape[0]))

    def refresh(state, ctx, key, round_index):
        return state

    def score(state, learner_state, goals):
        # Lower is chosen first: minus the log-density of a mixture around the desired goals.
        d2 = jnp.sum((goals[:, None, :] - state.goals[None]) ** 2, -1)
        sigma = _PICTURE_SIGMA * task.cell_size
        return -jax.nn.logsumexp(-0.5 * d2 / sigma ** 2, axis=1)

    strategy = pooled("crl", init, refresh, score, subset=1)
    return strategy._replace(per_episode=True) if task.drawn else strategy

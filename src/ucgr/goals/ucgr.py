"""ucgr: MinLSE goal selection (paper eq. 8-9, Algorithm 1).

S(g) = logsumexp_i f(s_i, a_i, g) over the critic batch's state-action pairs: how reachable g is
from the agent's experience. The agent commands the argmin: the least reachable achieved goal.

By default the candidates are the positive goals of the critic batch the update just used, and
their scores are that batch's logits-matrix columns, so selection costs no extra forward pass.
With ``ucgr_candidates=buffer`` the candidates are a fresh uniform sample of achieved goals from
the buffer, scored against the same batch's phi(s, a).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from ucgr.crl import buffer as replay
from ucgr.crl.networks import energy
from ucgr.goals.base import GoalStrategy, pooled


class Pool(NamedTuple):
    goals: jax.Array     # (K, D) candidates
    scores: jax.Array    # (K,) MinLSE scores
    sa_repr: jax.Array   # (K, d) phi(s_i, a_i) of the scoring batch (pictures)


def minlse_scores(sa_repr, g_repr, kind: str):
    """S(g_j) = logsumexp_i f(s_i, a_i, g_j): column logsumexps of the logits matrix."""
    return jax.nn.logsumexp(energy(sa_repr, g_repr, kind), axis=0)


def make(cfg, task, learner) -> GoalStrategy:
    k = cfg.batch_size

    def init(key, start_goals):
        idx = jnp.arange(k) % start_goals.shape[0]
        return Pool(start_goals[idx], jnp.zeros(k), jnp.zeros((k, cfg.repr_dim)))

    def refresh(state, ctx, key, round_index):
        sa = ctx.side["sa_repr"]
        if cfg.ucgr_candidates == "batch":
            return Pool(ctx.batch.goal, ctx.side["column_lse"], sa)
        goals = replay.sample_goals(ctx.buffer, key, k)
        return Pool(goals, minlse_scores(sa, learner.encode_g(ctx.learner.critic, goals), cfg.energy), sa)

    def score(state, learner_state, goals):
        return minlse_scores(state.sa_repr, learner.encode_g(learner_state.critic, goals), cfg.energy)

    def warm(state, buffer, learner_state, key):
        # Before any update there is no critic to score with: the prefill's achieved goals, equal.
        return Pool(replay.sample_goals(buffer, key, k), jnp.zeros(k), state.sa_repr)

    return pooled("ucgr", init, refresh, score, subset=cfg.ucgr_subset, warm=warm)

"""ucgr: MinLSE goal selection (paper eq. 8-9, Algorithm 1).

S(g) = logsumexp_i f(s_i, a_i, g) over the critic batch's state-action pairs: how reachable g is
from the agent's experience. The agent commands the argmin: the least reachable achieved goal.

By default the candidates are the positive goals of the critic batch the update just used, and
their scores are that batch's logits-matrix columns, so selection costs no extra forward pass.
With ``ucgr_candidates=buffer`` the candidates are a fresh uniform sample of achieved goals from
the buffer, scored against the same batch's phi(s, a). ``ucgr_candidates=final`` draws them as
JaxGCRL's ``UCGRGoalProposal`` does: ``FINAL_PAIRS`` state-action pairs from the buffer, the last
achieved goal of each one's episode a candidate, scored over those pairs, and every env commands
the single argmin.

With ``ucgr_rows=start`` the logsumexp runs over rows drawn from the task's start states instead
(every action where actions are discrete, uniform random ones otherwise): over buffer rows the
optimal critic makes eq. 8 flat in g, over start rows it tends to log p(g | start) / p(g), low for
goals far from the start (docs/minlse.md). A hypothesis beside eq. 8, not in its place.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from ucgr.crl import buffer as replay
from ucgr.crl.networks import energy
from ucgr.goals.base import GoalStrategy, pooled


# JaxGCRL's UCGRGoalProposal: num_samples (s, a) pairs, their trajectories' final states the candidates.
FINAL_PAIRS = 100


class Pool(NamedTuple):
    goals: jax.Array     # (K, D) candidates
    scores: jax.Array    # (K,) MinLSE scores
    sa_repr: jax.Array   # (K, d) phi(s_i, a_i) of the scoring batch (pictures)


def minlse_scores(sa_repr, g_repr, kind: str):
    """S(g_j) = logsumexp_i f(s_i, a_i, g_j): column logsumexps of the logits matrix."""
    return jax.nn.logsumexp(energy(sa_repr, g_repr, kind), axis=0)


def start_rows(task, learner, key, n: int):
    """(obs, action) rows at the task's start states: every action for each of ``n // A`` starts
    where actions are discrete, else ``n`` starts with uniform random actions."""
    if task.discrete:
        a = task.action_dim
        starts = max(1, n // a)
        obs = jax.vmap(task.train_reset)(jax.random.split(key, starts)).obs
        return jnp.repeat(obs, a, axis=0), jnp.tile(jnp.arange(a), starts)
    k_reset, k_act = jax.random.split(key)
    obs = jax.vmap(task.train_reset)(jax.random.split(k_reset, n)).obs
    return obs, learner.random_action(k_act, n)


def make(cfg, task, learner) -> GoalStrategy:
    final = cfg.ucgr_candidates == "final"
    k = FINAL_PAIRS if final else cfg.batch_size   # the pool's size
    from_start = cfg.ucgr_rows == "start"
    # A fixed start (Navix) needs one copy of its rows; a noisy one (mazes) a batch of them.
    n_rows = task.action_dim if task.discrete else cfg.batch_size

    def rows_repr(critic, key):
        obs, act = start_rows(task, learner, key, n_rows)
        return learner.encode_sa(critic, obs, act)

    def init(key, start_goals):
        idx = jnp.arange(k) % start_goals.shape[0]
        return Pool(start_goals[idx], jnp.zeros(k), jnp.zeros((n_rows if from_start else k, cfg.repr_dim)))

    def refresh(state, ctx, key, round_index):
        if from_start:
            k_rows, key = jax.random.split(key)
            sa = rows_repr(ctx.learner.critic, k_rows)
        elif not final:
            sa = ctx.side["sa_repr"]
        if final:   # pairs and candidates from one sample of the buffer, as JaxGCRL draws them
            pairs = replay.sample_final(ctx.buffer, key, k)
            if not from_start:
                sa = learner.encode_sa(ctx.learner.critic, pairs.obs, pairs.action)
            g = learner.encode_g(ctx.learner.critic, pairs.goal)
            return Pool(pairs.goal, minlse_scores(sa, g, cfg.energy), sa)
        if cfg.ucgr_candidates == "batch":
            if from_start:
                g = learner.encode_g(ctx.learner.critic, ctx.batch.goal)
                return Pool(ctx.batch.goal, minlse_scores(sa, g, cfg.energy), sa)
            return Pool(ctx.batch.goal, ctx.side["column_lse"], sa)
        goals = replay.sample_goals(ctx.buffer, key, k)
        return Pool(goals, minlse_scores(sa, learner.encode_g(ctx.learner.critic, goals), cfg.energy), sa)

    def score(state, learner_state, goals):
        return minlse_scores(state.sa_repr, learner.encode_g(learner_state.critic, goals), cfg.energy)

    def warm(state, buffer, learner_state, key):
        # Before any update there is no critic to score with: the prefill's achieved goals, equal.
        return Pool(replay.sample_goals(buffer, key, k), jnp.zeros(k), state.sa_repr)

    # JaxGCRL commands its one argmin to every environment: a subset as large as the pool
    return pooled("ucgr", init, refresh, score, subset=k if final else cfg.ucgr_subset, warm=warm)

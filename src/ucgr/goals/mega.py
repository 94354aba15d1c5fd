"""mega: MEGA's goal selection (Pitis et al., 2020): command the achieved goal of lowest density.

A Gaussian KDE (bandwidth 0.1 on standardised goals) is fitted on a sample of achieved goals from
the buffer, and a pool of ``mega_pool`` candidate achieved goals is scored with it (scoring costs
pool x sample kernel evaluations, which dominates MEGA's overhead); both are refreshed every
``mega_refit_every`` rounds, not every step. Each starting environment draws ``mega_candidates``
from the pool and takes the one of lowest log-density. Optional Q-cutoff, as in MEGA's code:
candidates whose critic value from the start state is below the threshold are never chosen.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from ucgr.crl import buffer as replay
from ucgr.goals import kde as kde_lib
from ucgr.goals.base import GoalStrategy


class Pool(NamedTuple):
    goals: jax.Array    # (P, D) candidate achieved goals
    scores: jax.Array   # (P,) KDE log-density (+inf where cut off)
    kde: kde_lib.KDE


def make(cfg, task, learner) -> GoalStrategy:
    n, pool = cfg.mega_kde_samples, cfg.mega_pool
    start_obs = task.reset(jax.random.PRNGKey(0)).obs

    def fit_and_score(key, buffer, learner_state):
        k_fit, k_pool = jax.random.split(key)
        kde = kde_lib.fit(replay.sample_goals(buffer, k_fit, n), cfg.mega_bandwidth)
        goals = replay.sample_goals(buffer, k_pool, pool)
        scores = kde_lib.log_density(kde, goals)
        if cfg.mega_q_cutoff is not None:
            q = learner.critic_value(learner_state, jnp.broadcast_to(start_obs, (pool, start_obs.shape[0])), goals)
            scores = jnp.where(q < cfg.mega_q_cutoff, jnp.inf, scores)
        return Pool(goals, scores, kde)

    def init(key, start_goals):
        idx = jnp.arange(pool) % start_goals.shape[0]
        d = start_goals.shape[1]
        empty = kde_lib.KDE(jnp.zeros((n, d)), jnp.zeros(d), jnp.ones(d), jnp.asarray(cfg.mega_bandwidth, jnp.float32))
        return Pool(start_goals[idx], jnp.zeros(pool), empty)

    def refresh(state, ctx, key, round_index):
        # round_index is not batched over seeds, so this stays a real branch under vmap.
        return jax.lax.cond(round_index % cfg.mega_refit_every == 0,
                            lambda: fit_and_score(key, ctx.buffer, ctx.learner), lambda: state)

    def score(state, learner_state, goals):
        return kde_lib.log_density(state.kde, goals)

    return GoalStrategy("mega", init, refresh, score, subset=cfg.mega_candidates)

"""mega: MEGA's goal selection (Pitis et al., 2020): command the achieved goal of lowest density.

As in their code (mrl's ``DensityAchievedGoalCuriosity``): every environment gets its own fresh
``mega_candidates`` achieved goals drawn from the buffer, scored by a Gaussian KDE (bandwidth 0.1
on standardised goals) fitted on ``mega_kde_samples`` achieved goals, and commands the candidate of
lowest log-density. The KDE is refitted and the candidates redrawn every ``mega_refit_every``
rounds; the default, once per episode length, gives every episode start candidates drawn since the
previous one at a fraction of the cost of a redraw every round (each env's candidates serve its
next reset). Optional Q-cutoff in the critic's own terms: each env drops the ``mega_q_cutoff``
fraction of its candidates that the critic scores least reachable from the start state.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from ucgr.crl import buffer as replay
from ucgr.goals import kde as kde_lib
from ucgr.goals.base import GoalStrategy


class Candidates(NamedTuple):
    goals: jax.Array    # (E, C, D) each env's own candidate achieved goals
    scores: jax.Array   # (E, C) KDE log-density (+inf where cut off)
    kde: kde_lib.KDE


def refit_every(cfg, task) -> int:
    """Rounds between refits: the setting, or once per episode (at least every round)."""
    if cfg.mega_refit_every is not None:
        return cfg.mega_refit_every
    return max(1, task.episode_length // cfg.unroll_length)


def q_cut(values, fraction: float):
    """+inf where a candidate's critic value is among the lowest ``fraction`` of its row (E, C)."""
    c = values.shape[-1]
    drop = int(fraction * c)
    if drop == 0:
        return jnp.zeros_like(values)
    rank = jnp.argsort(jnp.argsort(values, axis=-1), axis=-1)
    return jnp.where(rank < drop, jnp.inf, 0.0)


def make(cfg, task, learner) -> GoalStrategy:
    n, c, e = cfg.mega_kde_samples, cfg.mega_candidates, cfg.n_envs
    every = refit_every(cfg, task)
    start_obs = task.reset(jax.random.PRNGKey(0)).obs

    def fit_and_draw(key, buffer, learner_state):
        k_fit, k_cand = jax.random.split(key)
        kde = kde_lib.fit(replay.sample_goals(buffer, k_fit, n), cfg.mega_bandwidth)
        goals = replay.sample_goals(buffer, k_cand, e * c)
        scores = kde_lib.log_density(kde, goals).reshape(e, c)
        if cfg.mega_q_cutoff is not None:
            q = learner.critic_value(learner_state, jnp.broadcast_to(start_obs, (e * c, start_obs.shape[0])), goals)
            scores = scores + q_cut(q.reshape(e, c), cfg.mega_q_cutoff)
        return Candidates(goals.reshape(e, c, -1), scores, kde)

    def init(key, start_goals):
        d = start_goals.shape[1]
        idx = jnp.arange(e * c) % start_goals.shape[0]
        empty = kde_lib.KDE(jnp.zeros((n, d)), jnp.zeros(d), jnp.ones(d), jnp.asarray(cfg.mega_bandwidth, jnp.float32))
        return Candidates(start_goals[idx].reshape(e, c, d), jnp.zeros((e, c)), empty)

    def warm(state, buffer, learner_state, key):
        return fit_and_draw(key, buffer, learner_state)

    def refresh(state, ctx, key, round_index):
        # round_index is not batched over seeds, so this stays a real branch under vmap.
        return jax.lax.cond(round_index % every == 0,
                            lambda: fit_and_draw(key, ctx.buffer, ctx.learner), lambda: state)

    def propose(state, key, num_envs):
        best = jnp.argmin(state.scores, axis=1)
        return jnp.take_along_axis(state.goals, best[:, None, None], axis=1)[:, 0]

    def score(state, learner_state, goals):
        return kde_lib.log_density(state.kde, goals)

    return GoalStrategy("mega", init, refresh, score, propose=propose, warm=warm)

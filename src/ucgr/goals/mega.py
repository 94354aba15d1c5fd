"""mega: MEGA's goal selection (Pitis et al., 2020): command the achieved goal of lowest density.

As in their code (mrl's ``DensityAchievedGoalCuriosity``): every environment gets its own fresh
``mega_candidates`` achieved goals drawn from the buffer, scored by a Gaussian KDE (bandwidth 0.1
on standardised goals) fitted on ``mega_kde_samples`` achieved goals, and commands the candidate of
lowest log-density. The KDE is refitted and the candidates redrawn every ``mega_refit_every``
rounds; the default, once per episode length, gives every episode start candidates drawn since the
previous one at a fraction of the cost of a redraw every round (each env's candidates serve its
next reset). Optional Q-cutoff in the critic's own terms: each env drops the ``mega_q_cutoff``
fraction of its candidates that the critic scores least reachable from the start state.

With ``mega_q_adaptive`` the cut-off adapts as in mrl's ``AchievedGoalCuriosity``: once at least 10
commands have ended since the last adaptation, an intrinsic success rate (share of them whose goal
was achieved) of 0.7 or more lowers the cut-off fraction by ``mega_q_step`` (farther goals allowed),
0.3 or less raises it, never above its start ``mega_q_cutoff`` (mrl: the cutoff starts at its most
restrictive, -3). mrl's cut-off is in its Q's units (steps to the goal); ours is a quantile of the
critic's values, since a contrastive critic has no such unit. Where every candidate is cut, the one
the critic scores most reachable is taken (as in mrl).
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
    scores: jax.Array   # (E, C) KDE log-density (CUT - q where cut off)
    kde: kde_lib.KDE
    cut: jax.Array      # () the fraction of candidates cut off by the critic
    seen: jax.Array     # (2,) commands ended and reached at the last adaptation of ``cut``


# Score of a cut-off candidate, less its critic value: above any log-density, so it is only chosen
# where every candidate is cut, and then the most reachable one.
CUT = 1e9
# Intrinsic success thresholds and the episodes between adaptations (mrl's defaults).
SUCCESS_LOW, SUCCESS_HIGH, WINDOW = 0.3, 0.7, 10
# The adaptive cut-off's start where mega_q_cutoff is unset.
ADAPTIVE_START = 0.5


def refit_every(cfg, task) -> int:
    """Rounds between refits: the setting, or once per episode (at least every round)."""
    if cfg.mega_refit_every is not None:
        return cfg.mega_refit_every
    return max(1, task.episode_length // cfg.unroll_length)


def q_cut(values, fraction):
    """True where a candidate's critic value is among the lowest ``fraction`` of its row (E, C);
    ``fraction`` may be traced."""
    c = values.shape[-1]
    drop = jnp.floor(jnp.asarray(fraction, jnp.float32) * c + 1e-6)
    rank = jnp.argsort(jnp.argsort(values, axis=-1), axis=-1)
    return rank < drop


def adapt(cut, seen, commands, step: float, top: float):
    """mrl's dynamic cutoff in quantile terms: (cut, seen) after ``commands`` (ended, reached)."""
    ended, reached = commands[0] - seen[0], commands[1] - seen[1]
    rate = reached / jnp.maximum(ended, 1.0)
    ready = ended >= WINDOW
    new = jnp.where(rate >= SUCCESS_HIGH, cut - step, jnp.where(rate <= SUCCESS_LOW, cut + step, cut))
    new = jnp.clip(new, 0.0, top)
    return jnp.where(ready, new, cut), jnp.where(ready, commands, seen)


def make(cfg, task, learner) -> GoalStrategy:
    n, c, e = cfg.mega_kde_samples, cfg.mega_candidates, cfg.n_envs
    every = refit_every(cfg, task)
    start_obs = task.train_reset(jax.random.PRNGKey(0)).obs
    top = cfg.mega_q_cutoff if cfg.mega_q_cutoff is not None else (ADAPTIVE_START if cfg.mega_q_adaptive else 0.0)
    top = min(top, (c - 1) / c)     # at least one candidate is never cut
    use_q = cfg.mega_q_adaptive or cfg.mega_q_cutoff is not None

    def fit_and_draw(key, buffer, learner_state, cut, seen):
        k_fit, k_cand = jax.random.split(key)
        kde = kde_lib.fit(replay.sample_goals(buffer, k_fit, n), cfg.mega_bandwidth)
        goals = replay.sample_goals(buffer, k_cand, e * c)
        scores = kde_lib.log_density(kde, goals).reshape(e, c)
        if use_q:
            q = learner.critic_value(learner_state, jnp.broadcast_to(start_obs, (e * c, start_obs.shape[0])), goals)
            q = q.reshape(e, c)
            scores = jnp.where(q_cut(q, cut), CUT - q, scores)
        return Candidates(goals.reshape(e, c, -1), scores, kde, cut, seen)

    def init(key, start_goals):
        d = start_goals.shape[1]
        idx = jnp.arange(e * c) % start_goals.shape[0]
        empty = kde_lib.KDE(jnp.zeros((n, d)), jnp.zeros(d), jnp.ones(d), jnp.asarray(cfg.mega_bandwidth, jnp.float32))
        return Candidates(start_goals[idx].reshape(e, c, d), jnp.zeros((e, c)), empty,
                          jnp.asarray(top, jnp.float32), jnp.zeros(2, jnp.float32))

    def warm(state, buffer, learner_state, key):
        return fit_and_draw(key, buffer, learner_state, state.cut, state.seen)

    def refresh(state, ctx, key, round_index):
        def refit():
            cut, seen = state.cut, state.seen
            if cfg.mega_q_adaptive:
                cut, seen = adapt(cut, seen, ctx.commands, cfg.mega_q_step, top)
            return fit_and_draw(key, ctx.buffer, ctx.learner, cut, seen)

        # round_index is not batched over seeds, so this stays a real branch under vmap.
        return jax.lax.cond(round_index % every == 0, refit, lambda: state)

    def propose(state, key, num_envs):
        best = jnp.argmin(state.scores, axis=1)
        return jnp.take_along_axis(state.goals, best[:, None, None], axis=1)[:, 0]

    def taken(state, mask):
        # A goal an env took is not proposed to it again before the next refit: its next proposal is
        # its next-lowest density (mrl draws fresh candidates at every episode end; with on_reach=next
        # an env may take several goals between two refits).
        took = jax.nn.one_hot(jnp.argmin(state.scores, axis=1), c, dtype=bool) & mask[:, None]
        return state._replace(scores=jnp.where(took, jnp.inf, state.scores))

    def score(state, learner_state, goals):
        return kde_lib.log_density(state.kde, goals)

    return GoalStrategy("mega", init, refresh, score, propose=propose, warm=warm, taken=taken)

"""The goal-strategy interface.

Every strategy keeps a *scored pool* of candidate goals and refreshes it once per round, after
the round's updates; each environment that starts an episode then commands the lowest-scored of
its own random subset of the pool (drawn with replacement). The strategies differ in what the
pool is and how it is scored:

- crl: the task's desired goals, all scored equal, subset 1 -> uniform over the desired set;
- ucgr: the last critic batch's positive goals, scored by MinLSE S(g) (a column logsumexp);
- achieved: a fresh uniform sample of the buffer's achieved goals, all equal (the control);

MEGA instead keeps each environment's own fresh candidates (see mega.py) and overrides ``propose``.
After the random prefill, ``warm`` restarts the strategy from the prefill's achieved goals, so the
first training episodes command achieved goals (crl: the desired goals), never the start state.

A strategy is a bundle of pure functions, so the loop never needs to know which one it runs.
"""

from __future__ import annotations

from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp


class RefreshContext(NamedTuple):
    learner: Any        # LearnerState after the round's updates
    buffer: Any         # the replay buffer
    batch: Any          # the last critic batch (obs, action, goal)
    side: dict          # that batch's column_lse (K,) and sa_repr (K, d)
    commands: Any = None  # (2,) commands ended and of them reached, over the run (MEGA's adaptive cut-off)


class GoalStrategy(NamedTuple):
    name: str
    # init(key, start_goals (E, goal_dim)) -> state; state has fields goals (P, D) and scores (P,)
    init: Callable[..., Any]
    # refresh(state, ctx: RefreshContext, key, round_index) -> state
    refresh: Callable[..., Any]
    # score(state, learner_state, goals (M, D)) -> (M,): lower is chosen first (pictures only)
    score: Callable[..., Any]
    # propose(state, key, num_envs) -> (E, D): each env's next commanded goal
    propose: Callable[..., Any]
    # warm(state, buffer, learner_state, key) -> state, after the prefill
    warm: Callable[..., Any]
    # taken(state, mask (E,)) -> state, after a round's steps: the envs in ``mask`` took their proposal
    # (a strategy whose proposals are drawn afresh every round needs nothing here)
    taken: Callable[..., Any] = lambda state, mask: state
    # True: each env is commanded its own episode's evaluation goal (Task.episode_goal of its start)
    # where layouts are drawn, read when the episode starts; ``propose``, drawn once a round, cannot see it
    per_episode: bool = False


def pooled(name, init, refresh, score, subset: int, warm=None) -> GoalStrategy:
    """A strategy whose envs each take the argmin over their own random ``subset`` of one pool."""
    propose = lambda state, key, num_envs: select(state.goals, state.scores, key, num_envs, subset)
    return GoalStrategy(name, init, refresh, score, propose, warm or (lambda state, buffer, ls, key: state))


def select(goals, scores, key, num_envs: int, subset: int):
    """One goal per environment: the argmin of scores over its own random subset of the pool (drawn
    with replacement); a subset as large as the pool is the pool's single argmin for every env
    (Algorithm 1's one g*)."""
    if subset >= goals.shape[0]:
        return jnp.broadcast_to(goals[jnp.argmin(scores)], (num_envs,) + goals.shape[1:])
    idx = jax.random.randint(key, (num_envs, subset), 0, goals.shape[0])
    best = jnp.take_along_axis(idx, jnp.argmin(scores[idx], axis=1)[:, None], axis=1)[:, 0]
    return goals[best]

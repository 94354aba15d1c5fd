"""What the curriculum did, measured inside the compiled evaluation: how far and how varied the
commands were, whether they were reachable in their episode's layout, whether the strategy's score
sees the frontier (rarely visited cells, cells far from the start), whether the agent parks on
reached goals, and whether the evaluation goals were ever found in training. Also the arrays of the
curriculum picture, and the record of commands the training loop keeps for them (``CmdLog``). Pure
functions of the Trainer's carry.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ucgr.training import evaluate as evaluation
from ucgr.crl import buffer as replay

# Commanded goals kept for the curriculum pictures (per evaluation interval).
CMD_LOG = 2048
# Achieved goals sampled from the buffer for the curriculum pictures and the visit counts.
PICTURE_ACHIEVED = 2000
# Heatmap resolution of the curriculum picture, points per maze cell.
PICTURE_RES = 6
# Pool candidates whose scores are compared with their cells' visits and distances at each evaluation.
FRONTIER = 1024


class CmdLog(NamedTuple):
    goals: jax.Array      # (CMD_LOG, D) ring of recently commanded goals
    ptr: jax.Array        # () int32
    count: jax.Array      # () int32, commands since the last evaluation
    dist_sum: jax.Array   # () sum of |goal_xy - start_xy|
    dist_sq: jax.Array    # () sum of squares
    ended: jax.Array      # () commands that ended (episode end, or replaced under on_reach=next)
    ended_reached: jax.Array  # () of those, the ones whose goal was achieved while commanded
    steps: jax.Array      # () training steps (all envs)
    at_goal_steps: jax.Array  # () of those, steps on a commanded goal already achieved before the step
    # Where layouts are drawn (else None: a run's carry, and its checkpoints, keep their leaves):
    reachable: Any = None   # () of the commands since the last evaluation, those reachable in their episode's layout
    eval_steps: Any = None  # () training steps at their own episode's evaluation goal


def empty_cmd(goal_dim: int, drawn: bool = False) -> CmdLog:
    z = jnp.zeros((), jnp.float32)
    return CmdLog(jnp.zeros((CMD_LOG, goal_dim), jnp.float32), jnp.zeros((), jnp.int32),
                  jnp.zeros((), jnp.int32), z, z, z, z, z, z, *((z, z) if drawn else (None, None)))


def log_commands(cmd: CmdLog, done, goals, dist, reach=None) -> CmdLog:
    """``cmd`` after the envs in ``done`` (E,) took ``goals`` (E, D), at ``dist`` (E,) from their start
    and, where layouts are drawn, ``reach`` (E,): reachable in their episode's layout."""
    slot = jnp.where(done, (cmd.ptr + jnp.cumsum(done) - 1) % CMD_LOG, CMD_LOG)
    ring = cmd.goals.at[slot].set(goals, mode="drop")
    n = jnp.sum(done)
    cmd = cmd._replace(goals=ring, ptr=(cmd.ptr + n) % CMD_LOG, count=cmd.count + n,
                       dist_sum=cmd.dist_sum + jnp.sum(jnp.where(done, dist, 0.0)),
                       dist_sq=cmd.dist_sq + jnp.sum(jnp.where(done, dist ** 2, 0.0)))
    return cmd if cmd.reachable is None else cmd._replace(reachable=cmd.reachable + jnp.sum(done & reach))


def new_interval(cmd: CmdLog) -> CmdLog:
    """``cmd`` at the start of an evaluation interval: the counts zeroed, the ring kept."""
    z = jnp.zeros((), jnp.float32)
    drawn = {} if cmd.reachable is None else {"reachable": z, "eval_steps": z}
    return cmd._replace(count=jnp.zeros((), jnp.int32), dist_sum=z, dist_sq=z, ended=z, ended_reached=z, steps=z,
                        at_goal_steps=z, **drawn)


def picture_grid(task):
    """(N, 2) x-y points of the curriculum picture's score heatmap (None: a task without a layout)."""
    lay = task.layout
    if lay is None or task.xy_to_goal is None:
        return None
    size = task.cell_size
    xs = ((np.arange(lay.height * PICTURE_RES) + 0.5) / PICTURE_RES - 0.5) * size
    ys = ((np.arange(lay.width * PICTURE_RES) + 0.5) / PICTURE_RES - 0.5) * size
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    return jnp.asarray(np.stack([gx.ravel(), gy.ravel()], -1), jnp.float32)


def frontier(trainer, c, achieved, key) -> dict:
    """Does the strategy's score see the frontier? Up to FRONTIER candidates of its pool, their
    scores, how many of the ``achieved`` buffer goals share each one's cell, and the rank correlation
    of the two (positive: a low score marks a rarely visited cell); and of the scores with each cell's
    shortest-path distance from the start (negative: a low score marks a far cell)."""
    goals = c.strat.goals.reshape(-1, c.strat.goals.shape[-1])
    scores = c.strat.scores.reshape(-1)
    pick = jax.random.choice(jax.random.fold_in(key, 1), goals.shape[0], (min(FRONTIER, goals.shape[0]),),
                             replace=False)
    goals, scores = goals[pick], scores[pick]
    cell_of = lambda g: trainer._cell_index(trainer.task.goal_xy(g))
    per_cell = jax.ops.segment_sum(jnp.ones(achieved.shape[0]), cell_of(achieved), num_segments=trainer.num_cells)
    cells = cell_of(goals)
    visits, dist = per_cell[cells], trainer.start_dist[cells]
    return {"scores": scores, "visits": visits, "corr": evaluation.rank_correlation(scores, visits),
            "start_corr": evaluation.rank_correlation(scores, dist, dist >= 0)}


def curriculum(trainer, c, key):
    """(metrics, picture): the ``curriculum/*`` metrics of the evaluation interval that ends at ``c``
    and the arrays its curriculum frame is drawn from."""
    m = {}
    cnt = jnp.maximum(c.cmd.count, 1).astype(jnp.float32)
    mean = c.cmd.dist_sum / cnt
    m["curriculum/goal_dist_mean"] = mean
    m["curriculum/goal_dist_std"] = jnp.sqrt(jnp.maximum(c.cmd.dist_sq / cnt - mean ** 2, 0.0))
    m["curriculum/goals_commanded"] = c.cmd.count.astype(jnp.float32)
    # Of those, the share reachable in their episode's layout (a goal achieved in one draw may be a
    # wall in another; NaN where none was commanded). In one layout every commanded goal is: an
    # achieved goal of that layout, or its evaluation goal.
    m["curriculum/commanded_reachable"] = (jnp.ones((), jnp.float32) if c.cmd.reachable is None else
                                           jnp.where(c.cmd.count > 0, c.cmd.reachable / cnt, jnp.nan))
    # Over the interval's last CMD_LOG commands (the ring's newest entries).
    age = (c.cmd.ptr - 1 - jnp.arange(CMD_LOG)) % CMD_LOG
    distinct, top = evaluation.goal_diversity(c.cmd.goals, age < jnp.minimum(c.cmd.count, CMD_LOG))
    m["curriculum/distinct_goals"] = distinct
    m["curriculum/top_goal_share"] = top
    achieved = replay.sample_goals(c.buffer, key, PICTURE_ACHIEVED)
    front = frontier(trainer, c, achieved, key)
    m["curriculum/score_visits_corr"] = front["corr"]
    m["curriculum/score_start_dist_corr"] = front["start_corr"]
    mask = jnp.asarray(trainer.goal_cell_mask)
    m["curriculum/coverage"] = jnp.sum(c.visited & mask) / jnp.maximum(jnp.sum(mask), 1)
    # Exploration or learning? How often commanded goals are reached, how much of training is spent
    # standing on one already reached, and whether the evaluation goals were ever found in training.
    m["curriculum/commanded_reached"] = c.cmd.ended_reached / jnp.maximum(c.cmd.ended, 1.0)
    m["curriculum/at_goal_share"] = c.cmd.at_goal_steps / jnp.maximum(c.cmd.steps, 1.0)
    states = replay.sample_obs(c.buffer, jax.random.fold_in(key, 2), PICTURE_ACHIEVED)
    for s, sl in trainer.found_slices.items():
        if trainer.task.drawn:   # each episode has its own: the share of the interval's steps at theirs
            m[f"curriculum/eval_goal_found_{s}"] = c.cmd.eval_steps / jnp.maximum(c.cmd.steps, 1.0)
        else:   # the share of buffer states at an evaluation goal
            at_eval = trainer._at_goals(states, trainer.found_goals[sl])
            m[f"curriculum/eval_goal_found_{s}"] = jnp.mean(jnp.any(at_eval, axis=1).astype(jnp.float32))
        m[f"curriculum/eval_goals_ever_{s}"] = jnp.mean((c.first_found[sl] >= 0).astype(jnp.float32))
    picture = {"achieved": achieved, "commanded": c.cmd.goals, "commanded_n": jnp.minimum(c.cmd.count, CMD_LOG),
               "distinct": distinct, "top_share": top,
               "commanded_reached": m["curriculum/commanded_reached"],
               "at_goal_share": m["curriculum/at_goal_share"],
               "eval_goal_found": m["curriculum/eval_goal_found_easy"],
               "cand_scores": front["scores"], "cand_visits": front["visits"], "frontier_corr": front["corr"]}
    if trainer.picture_xy is not None:
        g = jax.vmap(trainer.task.xy_to_goal)(trainer.picture_xy)
        picture["score"] = trainer.strategy.score(c.strat, c.learner, g)
    return m, picture

"""What the curriculum did, measured inside the compiled evaluation: how far and how varied the
commands were, whether the strategy's score sees the frontier (rarely visited cells, cells far from
the start), whether the agent parks on reached goals, and whether the evaluation goals were ever
found in training. Also the arrays of the curriculum picture. Pure functions of the Trainer's carry.
"""

from __future__ import annotations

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

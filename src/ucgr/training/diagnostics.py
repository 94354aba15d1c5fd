"""Watching the curriculum, beside the algorithm: what the commands were (how far, how varied,
reachable in their episode's layout), whether the strategy's score sees the frontier (rarely
visited cells, cells far from the start), whether the agent parks on reached goals, whether the
evaluation goals were ever found in training, and the sums of the update metrics between two
evaluations.

Every counter lives in one ``Monitor`` pytree. A ``Watch`` is built once from the task (the cells
it counts, the evaluation goals it looks for, the picture's grid); ``Watch.observe`` updates the
monitor from each step's record (``ucgr.training.state.Step``), ``Watch.updated`` from each round's
update metrics, and ``Watch.report`` turns it into the ``curriculum/*`` and ``train/*`` metrics and
the arrays of the curriculum picture. The training loop never reads the monitor.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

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
    # Where layouts are drawn (else None: a run's state, and its checkpoints, keep their leaves):
    reachable: Any = None   # () of the commands since the last evaluation, those reachable in their episode's layout
    eval_steps: Any = None  # () training steps at their own episode's evaluation goal


class Monitor(NamedTuple):
    cmd: CmdLog
    visited: jax.Array      # (cells,) bool: goal cells some achieved goal has visited
    first_found: jax.Array  # (G,) int32: env step at which each evaluation goal was first achieved (-1: not yet)
    stats: dict             # sums of the update metrics since the last evaluation, and "n" updates
    start_xy: Any           # (E, 2) each episode's start where layouts are drawn, else None (the task's)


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


def goal_diversity(goals, valid):
    """How greedy a curriculum is: the number of distinct commanded goals among ``goals`` (L, D) where
    ``valid`` (L,) is set, and the share of them on the single most common one. Rows are compared
    exactly: the strategies command stored goals, so a repeat is an exact copy."""
    L = goals.shape[0]
    n = jnp.sum(valid)
    # invalid rows all become one row (the first valid one, or zeros), counted apart below
    first = goals[jnp.argmax(valid)]
    rows = jnp.where(valid[:, None], goals, first[None])
    _, inverse = jnp.unique(rows, axis=0, size=L, fill_value=0, return_inverse=True)
    counts = jax.ops.segment_sum(valid.astype(jnp.float32), inverse.reshape(-1), num_segments=L)
    return jnp.sum(counts > 0).astype(jnp.float32), jnp.max(counts) / jnp.maximum(n, 1)


def rank_correlation(x, y, mask=None):
    """Spearman's rank correlation of two (N,) arrays, ties given their average rank; NaN where
    either is constant (e.g. crl's equal scores). With ``mask`` (N,) bool, over the masked entries only."""
    m = jnp.ones(x.shape[0], bool) if mask is None else mask.astype(bool)
    n, out = jnp.sum(m), jnp.sum(~m)

    def ranks(v):
        # 0-based average ranks among the masked entries: the others are set to +inf, above them all;
        # a masked +inf shares its tie with them, so it is moved back by half their number
        r = jax.scipy.stats.rankdata(jnp.where(m, v, jnp.inf)) - 1.0
        return jnp.where(m & (v == jnp.inf), r - out / 2, r)

    w = m.astype(jnp.float32)
    rx, ry = (ranks(x) - (n - 1) / 2) * w, (ranks(y) - (n - 1) / 2) * w
    den = jnp.sqrt(jnp.sum(rx ** 2) * jnp.sum(ry ** 2))
    return jnp.where(den > 0, jnp.sum(rx * ry) / jnp.where(den > 0, den, 1.0), jnp.nan)


class Watch:
    """The monitor of one configuration: built once from the task (``Trainer``), pure functions of
    the monitor and the records the loop hands it."""

    def __init__(self, task, strategy, eval_sets):
        self.task, self.strategy = task, strategy
        lay = task.layout
        self.num_cells = lay.height * lay.width if lay is not None else 1
        self.goal_cell_mask = np.zeros(self.num_cells, bool)
        if lay is not None:
            for (i, j) in lay.goal_cells:
                self.goal_cell_mask[i * lay.width + j] = True
        # Shortest 4-connected path from the start to each cell (-1: a wall, unreachable): what a
        # score that sees distance from the start should track (curriculum/score_start_dist_corr).
        self.start_dist = jnp.asarray(lay.bfs_distance().ravel() if lay is not None else -np.ones(1), jnp.float32)
        self.start_xy = jnp.asarray(task.start_xy if task.start_xy is not None else np.zeros(2), jnp.float32)
        self.picture_xy = picture_grid(task)
        # Every evaluation goal, each set's in turn: when was it first achieved in training?
        self.found_goals = jnp.concatenate([jnp.asarray(task.eval_goals[s], jnp.float32) for s in eval_sets])
        sizes = np.cumsum([0] + [len(task.eval_goals[s]) for s in eval_sets])
        self.found_slices = {s: slice(int(a), int(b)) for s, a, b in zip(eval_sets, sizes[:-1], sizes[1:])}

    # ------------------------------------------------------------------ the monitor's life
    def init(self, env, stats_like) -> Monitor:
        """A fresh monitor for ``env`` (E,) fresh env states; ``stats_like``: the update metrics' shapes."""
        stats = {k: jnp.zeros(v.shape, v.dtype) for k, v in stats_like.items()}
        stats["n"] = jnp.zeros((), jnp.float32)
        start_xy = self._starts(env) if self.task.drawn else None
        return Monitor(empty_cmd(self.task.goal_dim, self.task.drawn), jnp.zeros(self.num_cells, bool),
                       jnp.full(self.found_goals.shape[0], -1, jnp.int32), stats, start_xy)

    def restart(self, m: Monitor) -> Monitor:
        """After the prefill: the first training commands start a new record (the visits stay)."""
        return m._replace(cmd=empty_cmd(self.task.goal_dim, self.task.drawn))

    def updated(self, m: Monitor, metrics: dict, n) -> Monitor:
        """After ``n`` updates whose metrics (each (n,)) are ``metrics``."""
        stats = {k: m.stats[k] + jnp.sum(metrics[k]) for k in metrics}
        stats["n"] = m.stats["n"] + n
        return m._replace(stats=stats)

    def observe(self, m: Monitor, s, steps_before) -> Monitor:
        """After one step of every env (``s``, a ``Step``), the run at ``steps_before`` env steps."""
        task, cmd = self.task, m.cmd
        E = s.done.shape[0]
        counted = s.counted
        if m.start_xy is None:
            hit = jnp.any(self._at_goals(s.next_obs, self.found_goals), axis=0)
            start_xy, reach = self.start_xy, None
        else:   # each episode has its own evaluation goal: found where an env is at its own
            at_eval = jax.vmap(task.success)(s.next_obs, s.episode_goal).astype(bool)
            hit = jnp.any(at_eval)[None]
            cmd = cmd._replace(eval_steps=cmd.eval_steps + counted * jnp.sum(at_eval))
            start_xy = jnp.where(s.done[:, None], self._starts(s.env), m.start_xy)
            reach = jnp.ones(E, bool) if task.reachable is None else jax.vmap(task.reachable)(s.env, s.commanded)
        dist = jnp.linalg.norm(task.goal_xy(s.commanded) - start_xy, axis=-1)
        cmd = log_commands(cmd, s.change, s.commanded, dist, reach)
        now_reached = s.reached | s.at
        cmd = cmd._replace(
            ended=cmd.ended + counted * jnp.sum(s.change),
            ended_reached=cmd.ended_reached + counted * jnp.sum(s.change & now_reached),
            steps=cmd.steps + counted * E,
            at_goal_steps=cmd.at_goal_steps + counted * jnp.sum(s.at & s.reached))
        return m._replace(
            cmd=cmd, visited=m.visited.at[self.cell_index(task.goal_xy(s.next_goal))].set(True),
            first_found=jnp.where((m.first_found < 0) & hit, steps_before + E, m.first_found),
            start_xy=None if m.start_xy is None else start_xy)

    # ------------------------------------------------------------------ helpers
    def _starts(self, env):
        return self.task.goal_xy(jax.vmap(self.task.goal_of)(env.obs))

    def cell_index(self, xy):
        """The layout cell (flat index) of each x-y point (..., 2); 0 without a layout."""
        lay = self.task.layout
        if lay is None:
            return jnp.zeros(xy.shape[:-1], jnp.int32)
        ij = jnp.round(xy / self.task.cell_size).astype(jnp.int32)
        i = jnp.clip(ij[..., 0], 0, lay.height - 1)
        j = jnp.clip(ij[..., 1], 0, lay.width - 1)
        return i * lay.width + j

    def _at_goals(self, obs, goals):
        """success of each observation (N, obs_dim) against each goal (G, D): (N, G) bool."""
        return jax.vmap(jax.vmap(self.task.success, in_axes=(None, 0)), in_axes=(0, None))(obs, goals)

    # ------------------------------------------------------------------ reading it
    def frontier(self, c, achieved, key) -> dict:
        """Does the strategy's score see the frontier? Up to FRONTIER candidates of its pool, their
        scores, how many of the ``achieved`` buffer goals share each one's cell, and the rank
        correlation of the two (positive: a low score marks a rarely visited cell); and of the scores
        with each cell's shortest-path distance from the start (negative: a low score marks a far cell)."""
        goals = c.strat.goals.reshape(-1, c.strat.goals.shape[-1])
        scores = c.strat.scores.reshape(-1)
        pick = jax.random.choice(jax.random.fold_in(key, 1), goals.shape[0], (min(FRONTIER, goals.shape[0]),),
                                 replace=False)
        goals, scores = goals[pick], scores[pick]
        cell_of = lambda g: self.cell_index(self.task.goal_xy(g))
        per_cell = jax.ops.segment_sum(jnp.ones(achieved.shape[0]), cell_of(achieved), num_segments=self.num_cells)
        cells = cell_of(goals)
        visits, dist = per_cell[cells], self.start_dist[cells]
        return {"scores": scores, "visits": visits, "corr": rank_correlation(scores, visits),
                "start_corr": rank_correlation(scores, dist, dist >= 0)}

    def report(self, m: Monitor, c, key):
        """(monitor for the next interval, metrics, picture): the ``train/*`` and ``curriculum/*``
        metrics of the evaluation interval that ends at carry ``c`` and the arrays its curriculum
        frame is drawn from."""
        nu = jnp.maximum(m.stats["n"], 1.0)
        metrics = {f"train/{k}": v / nu for k, v in m.stats.items() if k != "n"}
        curriculum, picture = self.curriculum(m, c, key)
        stats = {k: jnp.zeros_like(v) for k, v in m.stats.items()}
        return m._replace(stats=stats, cmd=new_interval(m.cmd)), metrics | curriculum, picture

    def curriculum(self, mon: Monitor, c, key):
        m, cmd = {}, mon.cmd
        cnt = jnp.maximum(cmd.count, 1).astype(jnp.float32)
        mean = cmd.dist_sum / cnt
        m["curriculum/goal_dist_mean"] = mean
        m["curriculum/goal_dist_std"] = jnp.sqrt(jnp.maximum(cmd.dist_sq / cnt - mean ** 2, 0.0))
        m["curriculum/goals_commanded"] = cmd.count.astype(jnp.float32)
        # Of those, the share reachable in their episode's layout (a goal achieved in one draw may be a
        # wall in another; NaN where none was commanded). In one layout every commanded goal is: an
        # achieved goal of that layout, or its evaluation goal.
        m["curriculum/commanded_reachable"] = (jnp.ones((), jnp.float32) if cmd.reachable is None else
                                               jnp.where(cmd.count > 0, cmd.reachable / cnt, jnp.nan))
        # Over the interval's last CMD_LOG commands (the ring's newest entries).
        age = (cmd.ptr - 1 - jnp.arange(CMD_LOG)) % CMD_LOG
        distinct, top = goal_diversity(cmd.goals, age < jnp.minimum(cmd.count, CMD_LOG))
        m["curriculum/distinct_goals"] = distinct
        m["curriculum/top_goal_share"] = top
        achieved = replay.sample_goals(c.buffer, key, PICTURE_ACHIEVED)
        front = self.frontier(c, achieved, key)
        m["curriculum/score_visits_corr"] = front["corr"]
        m["curriculum/score_start_dist_corr"] = front["start_corr"]
        mask = jnp.asarray(self.goal_cell_mask)
        m["curriculum/coverage"] = jnp.sum(mon.visited & mask) / jnp.maximum(jnp.sum(mask), 1)
        # Exploration or learning? How often commanded goals are reached, how much of training is spent
        # standing on one already reached, and whether the evaluation goals were ever found in training.
        m["curriculum/commanded_reached"] = cmd.ended_reached / jnp.maximum(cmd.ended, 1.0)
        m["curriculum/at_goal_share"] = cmd.at_goal_steps / jnp.maximum(cmd.steps, 1.0)
        states = replay.sample_obs(c.buffer, jax.random.fold_in(key, 2), PICTURE_ACHIEVED)
        for s, sl in self.found_slices.items():
            if self.task.drawn:   # each episode has its own: the share of the interval's steps at theirs
                m[f"curriculum/eval_goal_found_{s}"] = cmd.eval_steps / jnp.maximum(cmd.steps, 1.0)
            else:   # the share of buffer states at an evaluation goal
                at_eval = self._at_goals(states, self.found_goals[sl])
                m[f"curriculum/eval_goal_found_{s}"] = jnp.mean(jnp.any(at_eval, axis=1).astype(jnp.float32))
            m[f"curriculum/eval_goals_ever_{s}"] = jnp.mean((mon.first_found[sl] >= 0).astype(jnp.float32))
        picture = {"achieved": achieved, "commanded": cmd.goals, "commanded_n": jnp.minimum(cmd.count, CMD_LOG),
                   "distinct": distinct, "top_share": top,
                   "commanded_reached": m["curriculum/commanded_reached"],
                   "at_goal_share": m["curriculum/at_goal_share"],
                   "eval_goal_found": m["curriculum/eval_goal_found_easy"],
                   "cand_scores": front["scores"], "cand_visits": front["visits"], "frontier_corr": front["corr"]}
        if self.picture_xy is not None:
            g = jax.vmap(self.task.xy_to_goal)(self.picture_xy)
            picture["score"] = self.strategy.score(c.strat, c.learner, g)
        return m, picture

    def first_found(self, monitor, seeds) -> dict:
        """Per evaluation set and seed, the env step at which each of its goals was first achieved in
        training (None: never), from a seed-batched monitor."""
        found = np.asarray(jax.device_get(monitor.first_found))
        return {name: {str(s): [int(v) if v >= 0 else None for v in found[i, sl]] for i, s in enumerate(seeds)}
                for name, sl in self.found_slices.items()}

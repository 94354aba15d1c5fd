"""The training loop: one compiled program, a pure function of a key.

A run is organised in *rounds*. Each round (Algorithm 1, one iteration):
  1. ``updates_per_round`` critic/actor/temperature updates on batches from the buffer;
  2. the goal strategy refreshes its scored pool (UCGR: from the last update's logits);
  3. every env draws its next commanded goal from the pool (used when its episode restarts);
  4. every env acts ``unroll_length`` steps with the stochastic policy; the steps are stored.
Before the first round the buffer is filled with random actions (Algorithm 1, line 2).

``make_train(cfg)`` returns a ``Trainer`` whose pieces (init, run_rounds, evaluate) are pure
functions; ``trainer.train(key)`` composes them with ``lax.scan`` into one program, so
``trainer.train_seeds(keys)`` (``jax.vmap(trainer.train)``) trains several seeds at once. The
command-line driver calls the same pieces chunk by chunk to show progress and write results as
they come.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ucgr import envs
from ucgr.envs.registry import is_discrete
from ucgr.training import diagnostics
from ucgr.training import evaluate as evaluation
from ucgr.config.checks import validated
from ucgr.config.defaults import resolved
from ucgr.config.settings import Config
from ucgr.crl import buffer as replay
from ucgr.crl.learner import Learner
from ucgr import goals as goals_lib
from ucgr.training.state import Acting, Carry, Episode

class Trainer:
    """Everything compiled for one configuration. Build with ``make_train(cfg)``."""

    def __init__(self, cfg: Config, constrain_batch=None):
        # the action space's defaults filled in from the registry's spec, before the task is built
        self.cfg = cfg = resolved(validated(cfg), is_discrete(cfg.env))
        self.task = task = envs.from_config(cfg)
        self.learner = Learner(cfg, task)
        self.strategy = goals_lib.make(cfg, task, self.learner)
        # crl on a distribution of layouts commands each env its own episode's evaluation goal
        self.per_episode = task.drawn and self.strategy.per_episode
        self.cap = replay.capacity_steps(cfg.buffer_size, cfg.num_envs, cfg.unroll_length)
        self.rounds_per_eval = cfg.rounds_per_eval
        self.total_rounds = self.rounds_per_eval * cfg.num_evals
        self.total_steps = (cfg.prefill_rounds + self.total_rounds) * cfg.steps_per_round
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
        self.picture_xy = diagnostics.picture_grid(task)
        # Evaluation: where the two sets are one (Navix), evaluate once and report it under both names;
        # beside a non-greedy discrete evaluation, the greedy figures too (e.g. easy/success_greedy).
        one_set = np.array_equal(task.eval_goals["easy"], task.eval_goals["hard"])
        self.eval_sets = ("easy",) if one_set else ("easy", "hard")
        self.eval_policies = {"": cfg.eval_policy}
        if task.discrete and cfg.eval_policy != "greedy":
            self.eval_policies["_greedy"] = "greedy"
        # Every evaluation goal, each set's in turn: when was it first achieved in training?
        self.found_goals = jnp.concatenate([jnp.asarray(task.eval_goals[s], jnp.float32) for s in self.eval_sets])
        sizes = np.cumsum([0] + [len(task.eval_goals[s]) for s in self.eval_sets])
        self.found_slices = {s: slice(int(a), int(b)) for s, a, b in zip(self.eval_sets, sizes[:-1], sizes[1:])}
        # Where the run is sharded over devices (parallel.placement): pins each batch to the device axis.
        self.constrain_batch = constrain_batch or (lambda batch: batch)

    # ------------------------------------------------------------------ helpers
    def _cell_index(self, xy):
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

    def _zero_stats(self):
        names = ("critic_loss", "actor_loss", "alpha_loss", "alpha", "entropy", "critic_nce", "critic_reg",
                 "accuracy", "logits_pos", "logits_neg", "grad_norm_critic", "grad_norm_actor")
        d = {k: jnp.zeros((), jnp.float32) for k in names}
        d["n"] = jnp.zeros((), jnp.float32)
        return d

    def _empty_cmd(self):
        return diagnostics.empty_cmd(self.task.goal_dim, self.task.drawn)

    def _reset(self, key, n: int):
        """``n`` fresh training episodes (where layouts are drawn: from training keys only)."""
        keys = jax.random.split(key, n)
        return jax.vmap(self.task.reset)(evaluation.layout_keys(keys, evaluation=False) if self.task.drawn else keys)

    def _episode(self, env):
        """The Episode record of fresh ``env`` states (None where layouts are not drawn)."""
        task = self.task
        if not task.drawn:
            return None
        return Episode(jax.vmap(task.episode_goal)(env), task.goal_xy(jax.vmap(task.goal_of)(env.obs)))

    # ------------------------------------------------------------------ acting
    def rollout(self, c: Carry, pending, key, learning) -> Carry:
        """``unroll_length`` steps of every env; auto-reset at the time limit or termination. Actions
        are the policy's where ``learning`` (a bool, or a traced one), uniform random where not.

        An env takes ``pending`` (its next commanded goal) when its episode restarts, and under
        ``on_reach=next`` also as soon as it achieves its current goal (once a round: ``pending`` is
        drawn once a round). Under ``on_reach=explore`` each step spent at the commanded goal adds
        ``go_explore`` to the env's random-action probability until its next goal (Pitis et al.).
        Where layouts are drawn (``Task.drawn``), each new episode's layout comes from a training key
        and crl commands that episode's own evaluation goal in place of ``pending``."""
        cfg, task = self.cfg, self.task
        E, T = cfg.num_envs, task.episode_length
        v_step, v_goal_of = jax.vmap(task.step), jax.vmap(task.goal_of)
        v_success = jax.vmap(task.success)
        explore = cfg.on_reach == "explore"
        learn = jnp.asarray(learning, bool)

        def step(s: Acting, k):
            env, t, goal, at_goal, cmd, episode = s.env, s.t, s.goal, s.at_goal, s.cmd, s.episode
            k_act, k_reset, k_eps, k_rand = jax.random.split(k, 4)
            if learning is False:
                action = self.learner.random_action(k_rand, E)
            else:
                action = self.learner.act(c.learner.actor, env.obs, goal, k_act)
                # epsilon-uniform behaviour (see Config.explore_eps): a state where the policy has
                # collapsed still sees every action now and then, so the critic can correct it;
                # the prefill (learning false) acts at random throughout (Algorithm 1, line 2).
                if learning is not True or cfg.explore_eps > 0 or explore:
                    eps = cfg.explore_eps + (cfg.go_explore * at_goal if explore else 0.0)
                    rand = self.learner.random_action(k_rand, E)
                    take = (jax.random.uniform(k_eps, (E,)) < eps) | jnp.logical_not(learning)
                    action = jnp.where(take.reshape((-1,) + (1,) * (action.ndim - 1)), rand, action)
            nxt, terminated = v_step(env, action)
            next_goal = v_goal_of(nxt.obs)
            at = v_success(nxt.obs, goal).astype(bool)
            t1 = t + 1
            done = terminated | (t1 >= T)
            # on_reach=next: a reached goal is replaced by this round's proposal at once (the episode goes on)
            switch = (at & ~s.consumed & learn & ~done) if cfg.on_reach == "next" else jnp.zeros(E, bool)
            change = done | switch
            fresh = self._reset(k_reset, E)
            where_done = lambda a, b: jnp.where(done.reshape((-1,) + (1,) * (a.ndim - 1)), a, b)
            env2 = jax.tree.map(where_done, fresh, nxt)
            counted = learn.astype(jnp.float32)
            if episode is None:
                hit = jnp.any(self._at_goals(nxt.obs, self.found_goals), axis=0)
                commanded, start_xy, reach = pending, self.start_xy, None
            else:   # each episode has its own evaluation goal: found where an env is at its own
                at_eval = v_success(nxt.obs, episode.goal).astype(bool)
                hit = jnp.any(at_eval)[None]
                cmd = cmd._replace(eval_steps=cmd.eval_steps + counted * jnp.sum(at_eval))
                episode = jax.tree.map(where_done, self._episode(fresh), episode)
                commanded = episode.goal if self.per_episode else pending
                start_xy = episode.start_xy
                reach = jnp.ones(E, bool) if task.reachable is None else jax.vmap(task.reachable)(env2, commanded)
            goal2 = jnp.where(change[:, None], commanded, goal)
            now_reached = s.reached | at
            dist = jnp.linalg.norm(task.goal_xy(commanded) - start_xy, axis=-1)
            cmd = diagnostics.log_commands(cmd, change, commanded, dist, reach)
            cmd = cmd._replace(
                ended=cmd.ended + counted * jnp.sum(change),
                ended_reached=cmd.ended_reached + counted * jnp.sum(change & now_reached),
                steps=cmd.steps + counted * E,
                at_goal_steps=cmd.at_goal_steps + counted * jnp.sum(at & s.reached))
            out = (env.obs, action, next_goal, s.ep_id)
            return Acting(env=env2, t=jnp.where(done, 0, t1), ep_id=s.ep_id + done, goal=goal2,
                          reached=jnp.where(change, False, now_reached), at_goal=jnp.where(change, 0, at_goal + at),
                          consumed=s.consumed | switch, took=s.took | change,
                          visited=s.visited.at[self._cell_index(task.goal_xy(next_goal))].set(True), cmd=cmd,
                          first_found=jnp.where((s.first_found < 0) & hit, s.steps + E, s.first_found),
                          steps=s.steps + E, episode=episode), out

        keys = jax.random.split(key, cfg.unroll_length)
        s0 = Acting(env=c.env, t=c.t, ep_id=c.ep_id, goal=c.goal, reached=c.reached, at_goal=c.at_goal,
                    consumed=jnp.zeros(E, bool), took=jnp.zeros(E, bool), visited=c.visited, cmd=c.cmd,
                    first_found=c.first_found, steps=c.env_steps, episode=c.episode)
        s, (obs, act, ng, eid) = jax.lax.scan(step, s0, keys)
        buf = replay.insert(c.buffer, obs, act, ng, eid)
        commands = c.commands + jnp.stack([s.cmd.ended - c.cmd.ended, s.cmd.ended_reached - c.cmd.ended_reached])
        return c._replace(env=s.env, t=s.t, ep_id=s.ep_id, goal=s.goal, reached=s.reached, at_goal=s.at_goal,
                          buffer=buf, visited=s.visited, cmd=s.cmd, commands=commands, first_found=s.first_found,
                          env_steps=s.steps, strat=self.strategy.taken(c.strat, s.took), episode=s.episode)

    # ------------------------------------------------------------------ pieces
    def fresh(self, key) -> Carry:
        """Fresh learner, envs and buffer (no experience yet)."""
        cfg, task = self.cfg, self.task
        k_learn, k_env, k_strat, k_run = jax.random.split(key, 4)
        env = self._reset(k_env, cfg.num_envs)
        start_goals = jax.vmap(task.goal_of)(env.obs)
        strat = self.strategy.init(k_strat, start_goals)
        E = cfg.num_envs
        # stagger: each env's first episode starts part-way through its time limit, so the envs reach
        # their time limits (and take new goals) spread over the episode instead of all at once
        t0 = (jax.random.randint(jax.random.fold_in(k_env, 1), (E,), 0, task.episode_length) if cfg.stagger
              else jnp.zeros(E, jnp.int32))
        episode, cmd, stats = self._episode(env), self._empty_cmd(), self._zero_stats()
        buffer = replay.init(self.cap, cfg.num_envs, task.obs_dim, task.goal_dim, task.action_dim, task.discrete,
                             task.obs_levels, task.goal_levels)
        return Carry(
            learner=self.learner.init(k_learn), env=env,
            t=t0, ep_id=jnp.zeros(E, jnp.int32),
            goal=start_goals, reached=jnp.zeros(E, bool), at_goal=jnp.zeros(E, jnp.int32),
            commands=jnp.zeros(2, jnp.float32),
            first_found=jnp.full(self.found_goals.shape[0], -1, jnp.int32),
            buffer=buffer, strat=strat, key=k_run, env_steps=jnp.zeros((), jnp.int32),
            visited=jnp.zeros(self.num_cells, bool), cmd=cmd, stats=stats, episode=episode)

    def prefill(self, c: Carry) -> Carry:
        """The random-policy prefill (Algorithm 1, line 2): ``prefill_rounds`` rounds without
        updates, then ``after_prefill``. The driver runs the same rounds through its compiled
        ``run_rounds`` (learning false), so the environment step is compiled once, not twice."""
        return self.after_prefill(self.run_rounds(c, 0, self.cfg.prefill_rounds, learning=False))

    def after_prefill(self, c: Carry) -> Carry:
        """The first training episodes command what the strategy makes of the prefill's achieved
        goals (crl: its desired goals), not the start state the envs began with."""
        cfg = self.cfg
        key, k_warm, k_sel = jax.random.split(c.key, 3)
        strat = self.strategy.warm(c.strat, c.buffer, c.learner, k_warm)
        goal = c.episode.goal if self.per_episode else self.strategy.propose(strat, k_sel, cfg.num_envs)
        E = cfg.num_envs
        return c._replace(key=key, strat=strat, goal=goal, cmd=self._empty_cmd(), reached=jnp.zeros(E, bool),
                          at_goal=jnp.zeros(E, jnp.int32))

    def init(self, key) -> Carry:
        """Fresh learner, envs and buffer, then the random-policy prefill (one seed; see init_seeds)."""
        return self.prefill(self.fresh(key))

    def init_seeds(self, keys) -> Carry:
        """``init`` for a batch of seeds. Vmapped in two steps so that every leaf of the carry is
        batched before the prefill's scan is traced: from a carry that is only partly batched (the
        envs' reset state is the same for every seed), JAX's scan batching rule batches the whole
        body again on each pass until the batched set settles (about a second a pass for Navix)."""
        return jax.vmap(self.prefill)(jax.vmap(self.fresh)(keys))

    def round(self, c: Carry, round_index, learning=True) -> Carry:
        """One iteration of Algorithm 1: updates, goal-pool refresh, goal draw, experience. With
        ``learning`` false (the prefill) there are no updates or refresh and actions are random."""
        cfg = self.cfg
        key, k_upd, k_ref, k_sel, k_roll = jax.random.split(c.key, 5)

        def update(ls, k):
            k_batch, k_loss = jax.random.split(k)
            batch = self.constrain_batch(replay.sample(c.buffer, k_batch, cfg.batch_size, cfg.gamma))
            ls, metrics, side = self.learner.update(ls, batch, k_loss)
            return ls, (metrics, batch, side)

        def learn(_):
            learner, (metrics, batches, sides) = jax.lax.scan(update, c.learner,
                                                              jax.random.split(k_upd, cfg.updates_per_round))
            last = lambda tree: jax.tree.map(lambda x: x[-1], tree)
            ctx = goals_lib.RefreshContext(learner, c.buffer, last(batches), last(sides), c.commands)
            strat = self.strategy.refresh(c.strat, ctx, k_ref, round_index)
            stats = {k: c.stats[k] + jnp.sum(metrics[k]) for k in metrics}
            stats["n"] = c.stats["n"] + cfg.updates_per_round
            return learner, strat, stats

        if learning is True or learning is False:
            learner, strat, stats = learn(None) if learning else (c.learner, c.strat, c.stats)
        else:   # one compiled program serves the prefill and training (``learning`` is not batched)
            learner, strat, stats = jax.lax.cond(learning, learn, lambda _: (c.learner, c.strat, c.stats), None)
        pending = self.strategy.propose(strat, k_sel, cfg.num_envs)
        c = c._replace(learner=learner, strat=strat, key=key, stats=stats)
        return self.rollout(c, pending, k_roll, learning)

    def run_rounds(self, c: Carry, first_round, n, learning=True) -> Carry:
        """``n`` rounds (a static or traced count) from round ``first_round``; ``learning`` false for
        the prefill. ``first_round``, ``n`` and ``learning`` must not be batched over seeds (see mega)."""
        def body(i, c):
            return self.round(c, jnp.asarray(first_round, jnp.int32) + i, learning)

        return jax.lax.fori_loop(0, n, body, c)

    def evaluate(self, c: Carry):
        """The policy (``eval_policy``) on the easy and hard sets; returns (carry, metrics, picture)."""
        cfg, task = self.cfg, self.task
        key, k_eval, k_pic = jax.random.split(c.key, 3)
        n = cfg.eval_episodes
        sets, one_set = self.eval_sets, len(self.eval_sets) == 1
        goals = jnp.concatenate([
            jnp.asarray(task.eval_goals[s], jnp.float32)[np.arange(n) % len(task.eval_goals[s])] for s in sets])
        # The curriculum's picture first: it reads the carry as training left it, as the rollouts do.
        curriculum, picture = diagnostics.curriculum(self, c, k_pic)
        policies = {suffix: self._eval_policy(c, kind) for suffix, kind in self.eval_policies.items()}
        # where layouts are drawn, each episode's own goal on a layout of an evaluation key (rollout)
        metrics = evaluation.policy_metrics(task, policies, sets, goals, n, k_eval)
        if one_set:
            metrics |= {"hard/" + k[len("easy/"):]: v for k, v in list(metrics.items())}
        nu = jnp.maximum(c.stats["n"], 1.0)
        for k, v in c.stats.items():
            if k != "n":
                metrics[f"train/{k}"] = v / nu
        metrics |= curriculum
        if one_set:
            for k in ("eval_goal_found", "eval_goals_ever"):
                metrics[f"curriculum/{k}_hard"] = metrics[f"curriculum/{k}_easy"]
        metrics["env_steps"] = c.env_steps
        c = c._replace(key=key, stats=self._zero_stats(), cmd=diagnostics.new_interval(c.cmd))
        return c, metrics, picture

    def _eval_policy(self, c: Carry, kind: str):
        """policy(obs, goals, key) -> actions for evaluation: greedy, sampled, or (discrete actions)
        the exact maximiser the actor approximates, argmax_a f(s, a, g)."""
        if kind == "critic":
            return lambda obs, g, k: jnp.argmax(self.learner.q_all(c.learner.critic, obs, g), -1)
        return lambda obs, g, k: self.learner.act(c.learner.actor, obs, g, k, deterministic=kind == "greedy")

    def compiled(self) -> "Compiled":
        """The jitted pieces a driver calls chunk by chunk, vmapped over seeds (``Compiled``)."""
        return _compile(self)

    # ------------------------------------------------------------------ the whole run
    def train(self, key):
        """The whole run as one pure function of a key (``train_seeds`` for several at once).

        Returns (final carry, metrics) with one row per evaluation in every metric.
        """
        return self._train_from(self.fresh(key))

    def train_seeds(self, keys):
        """``jax.vmap(train)(keys)``, with the carry batched before any scan (see init_seeds)."""
        return jax.vmap(self._train_from)(jax.vmap(self.fresh)(keys))

    def _train_from(self, c: Carry):
        c = self.prefill(c)

        def block(c, e):
            c = self.run_rounds(c, e * self.rounds_per_eval, self.rounds_per_eval)
            c, metrics, _ = self.evaluate(c)
            return c, metrics

        return jax.lax.scan(block, c, jnp.arange(self.cfg.num_evals))


class Compiled(NamedTuple):
    """The jitted pieces a driver calls, each vmapped over seeds (see ``Trainer.compiled``)."""
    fresh: Any          # keys -> carry
    chunk: Any          # (carry, first_round, n_rounds, learning) -> carry; carry donated
    after_prefill: Any  # carry -> carry; donated
    evaluate: Any       # carry -> (carry, metrics, picture); donated
    finite: Any         # carry -> {what: all finite}


def _compile(trainer: Trainer) -> Compiled:
    """The driver's pieces of ``trainer``, jitted and vmapped over seeds (the runner, ``ucgr bench``
    and ``ucgr render`` use these). The carry is donated: without that the old and new training state
    (mostly the replay buffer) are alive together, twice the memory. The round count and ``learning``
    are traced, so the random prefill runs through ``chunk`` too: the environment step is compiled
    once before the first update, not twice."""
    def finite(c):
        params = jax.tree.leaves((c.learner.critic, c.learner.actor, c.learner.log_alpha))
        return {"parameters": jnp.all(jnp.array([jnp.all(jnp.isfinite(x)) for x in params])),
                **{k: jnp.all(jnp.isfinite(v)) for k, v in c.stats.items()}}

    return Compiled(fresh=jax.jit(jax.vmap(trainer.fresh)),
                    chunk=jax.jit(jax.vmap(trainer.run_rounds, in_axes=(0, None, None, None)), donate_argnums=0),
                    after_prefill=jax.jit(jax.vmap(trainer.after_prefill), donate_argnums=0),
                    evaluate=jax.jit(jax.vmap(trainer.evaluate), donate_argnums=0),
                    finite=jax.jit(finite))


def make_train(cfg: Config, constrain_batch=None) -> Trainer:
    return Trainer(cfg, constrain_batch)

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
from ucgr.training.state import Acting, Carry, State, Step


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
        # Evaluation: where the two sets are one (Navix), evaluate once and report it under both names;
        # beside a non-greedy discrete evaluation, the greedy figures too (e.g. easy/success_greedy).
        one_set = np.array_equal(task.eval_goals["easy"], task.eval_goals["hard"])
        self.eval_sets = ("easy",) if one_set else ("easy", "hard")
        self.eval_policies = {"": cfg.eval_policy}
        if task.discrete and cfg.eval_policy != "greedy":
            self.eval_policies["_greedy"] = "greedy"
        self.watch = diagnostics.Watch(task, self.strategy, self.eval_sets)
        # Where the run is sharded over devices (parallel.placement): pins each batch to the device axis.
        self.constrain_batch = constrain_batch or (lambda batch: batch)
        self._metrics_like = None   # the update's metric shapes, traced once (fresh() is traced often)

    # ------------------------------------------------------------------ helpers
    def _reset(self, key, n: int):
        """``n`` fresh training episodes (on training layouts where the task draws them)."""
        return jax.vmap(self.task.train_reset)(jax.random.split(key, n))

    def _episode_goal(self, env):
        """Each fresh ``env`` state's evaluation goal where layouts are drawn (else None)."""
        return jax.vmap(self.task.episode_goal)(env) if self.task.drawn else None

    def _sample(self, buffer, key):
        return self.constrain_batch(replay.sample(buffer, key, self.cfg.batch_size, self.cfg.gamma))

    def _update_metrics_like(self, learner_state, buffer, key):
        """The shapes of the metrics one update returns (what the monitor sums), traced on the first
        call only: they are the same for every state of one configuration."""
        if self._metrics_like is None:
            self._metrics_like = jax.eval_shape(lambda ls, b, k: self.learner.update(ls, self._sample(b, k), k)[1],
                                                learner_state, buffer, key)
        return self._metrics_like

    # ------------------------------------------------------------------ acting
    def rollout(self, st: State, pending, key, learning) -> State:
        """``unroll_length`` steps of every env; auto-reset at the time limit or termination. Actions
        are the policy's where ``learning`` (a bool, or a traced one), uniform random where not.

        An env takes ``pending`` (its next commanded goal) when its episode restarts, and under
        ``on_reach=next`` also as soon as it achieves its current goal (once a round: ``pending`` is
        drawn once a round). Under ``on_reach=explore`` each step spent at the commanded goal adds
        ``go_explore`` to the env's random-action probability until its next goal (Pitis et al.).
        Where layouts are drawn (``Task.drawn``), each new episode's layout comes from a training key
        and crl commands that episode's own evaluation goal in place of ``pending``. Each step's
        record (``Step``) goes to the buffer and to the monitor."""
        cfg, task = self.cfg, self.task
        c = st.carry
        E, T = cfg.num_envs, task.episode_length
        v_step, v_goal_of = jax.vmap(task.step), jax.vmap(task.goal_of)
        v_success = jax.vmap(task.success)
        explore = cfg.on_reach == "explore"
        learn = jnp.asarray(learning, bool)
        counted = learn.astype(jnp.float32)

        def act(s: Acting, k_act, k_eps, k_rand):
            if learning is False:
                return self.learner.random_action(k_rand, E)
            action = self.learner.act(c.learner.actor, s.env.obs, s.goal, k_act)
            # epsilon-uniform behaviour (see Config.explore_eps): a state where the policy has
            # collapsed still sees every action now and then, so the critic can correct it;
            # the prefill (learning false) acts at random throughout (Algorithm 1, line 2).
            if learning is not True or cfg.explore_eps > 0 or explore:
                eps = cfg.explore_eps + (cfg.go_explore * s.at_goal if explore else 0.0)
                rand = self.learner.random_action(k_rand, E)
                take = (jax.random.uniform(k_eps, (E,)) < eps) | jnp.logical_not(learning)
                action = jnp.where(take.reshape((-1,) + (1,) * (action.ndim - 1)), rand, action)
            return action

        def step(carried, k):
            s, mon = carried
            k_act, k_reset, k_eps, k_rand = jax.random.split(k, 4)
            action = act(s, k_act, k_eps, k_rand)
            nxt, terminated = v_step(s.env, action)
            at = v_success(nxt.obs, s.goal).astype(bool)
            t1 = s.t + 1
            done = terminated | (t1 >= T)
            # on_reach=next: a reached goal is replaced by this round's proposal at once (the episode goes on)
            switch = (at & ~s.consumed & learn & ~done) if cfg.on_reach == "next" else jnp.zeros(E, bool)
            change = done | switch
            fresh = self._reset(k_reset, E)
            where_done = lambda a, b: jnp.where(done.reshape((-1,) + (1,) * (a.ndim - 1)), a, b)
            env = jax.tree.map(where_done, fresh, nxt)
            episode_goal = None if s.episode_goal is None else where_done(self._episode_goal(fresh), s.episode_goal)
            commanded = episode_goal if self.per_episode else pending
            now_reached = s.reached | at
            rec = Step(obs=s.env.obs, action=action, next_goal=v_goal_of(nxt.obs), ep_id=s.ep_id, next_obs=nxt.obs,
                       env=env, done=done, change=change, commanded=commanded, at=at, reached=s.reached,
                       episode_goal=s.episode_goal, counted=counted)
            mon = self.watch.observe(mon, rec, s.env_steps)
            s = Acting(env=env, t=jnp.where(done, 0, t1), ep_id=s.ep_id + done,
                       goal=jnp.where(change[:, None], commanded, s.goal),
                       reached=jnp.where(change, False, now_reached), at_goal=jnp.where(change, 0, s.at_goal + at),
                       episode_goal=episode_goal, env_steps=s.env_steps + E,
                       consumed=s.consumed | switch, took=s.took | change)
            ended = counted * jnp.stack([jnp.sum(change), jnp.sum(change & now_reached)])
            return (s, mon), (rec.obs, rec.action, rec.next_goal, rec.ep_id, ended)

        keys = jax.random.split(key, cfg.unroll_length)
        s0 = Acting.of(c, consumed=jnp.zeros(E, bool), took=jnp.zeros(E, bool))
        (s, mon), (obs, act_, ng, eid, ended) = jax.lax.scan(step, (s0, st.monitor), keys)
        c = s.into(c)._replace(buffer=replay.insert(c.buffer, obs, act_, ng, eid),
                               commands=c.commands + jnp.sum(ended, axis=0),
                               strat=self.strategy.taken(c.strat, s.took))
        return State(c, mon)

    # ------------------------------------------------------------------ pieces
    def fresh(self, key) -> State:
        """Fresh learner, envs and buffer (no experience yet), and a fresh monitor."""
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
        buffer = replay.init(self.cap, cfg.num_envs, task.obs_dim, task.goal_dim, task.action_dim, task.discrete,
                             task.obs_levels, task.goal_levels)
        learner = self.learner.init(k_learn)
        carry = Carry(
            learner=learner, env=env, t=t0, ep_id=jnp.zeros(E, jnp.int32),
            goal=start_goals, reached=jnp.zeros(E, bool), at_goal=jnp.zeros(E, jnp.int32),
            episode_goal=self._episode_goal(env), commands=jnp.zeros(2, jnp.float32),
            buffer=buffer, strat=strat, key=k_run, env_steps=jnp.zeros((), jnp.int32))
        monitor = self.watch.init(env, self._update_metrics_like(learner, buffer, k_run))
        return State(carry, monitor)

    def prefill(self, st: State) -> State:
        """The random-policy prefill (Algorithm 1, line 2): ``prefill_rounds`` rounds without
        updates, then ``after_prefill``. The driver runs the same rounds through its compiled
        ``run_rounds`` (learning false), so the environment step is compiled once, not twice."""
        return self.after_prefill(self.run_rounds(st, 0, self.cfg.prefill_rounds, learning=False))

    def after_prefill(self, st: State) -> State:
        """The first training episodes command what the strategy makes of the prefill's achieved
        goals (crl: its desired goals), not the start state the envs began with."""
        cfg, c = self.cfg, st.carry
        key, k_warm, k_sel = jax.random.split(c.key, 3)
        strat = self.strategy.warm(c.strat, c.buffer, c.learner, k_warm)
        goal = c.episode_goal if self.per_episode else self.strategy.propose(strat, k_sel, cfg.num_envs)
        E = cfg.num_envs
        c = c._replace(key=key, strat=strat, goal=goal, reached=jnp.zeros(E, bool), at_goal=jnp.zeros(E, jnp.int32))
        return State(c, self.watch.restart(st.monitor))

    def init(self, key) -> State:
        """Fresh learner, envs and buffer, then the random-policy prefill (one seed; see init_seeds)."""
        return self.prefill(self.fresh(key))

    def init_seeds(self, keys) -> State:
        """``init`` for a batch of seeds. Vmapped in two steps so that every leaf of the state is
        batched before the prefill's scan is traced: from a state that is only partly batched (the
        envs' reset state is the same for every seed), JAX's scan batching rule batches the whole
        body again on each pass until the batched set settles (about a second a pass for Navix)."""
        return jax.vmap(self.prefill)(jax.vmap(self.fresh)(keys))

    def round(self, st: State, round_index, learning=True) -> State:
        """One iteration of Algorithm 1: updates, goal-pool refresh, goal draw, experience. With
        ``learning`` false (the prefill) there are no updates or refresh and actions are random."""
        cfg, c = self.cfg, st.carry
        key, k_upd, k_ref, k_sel, k_roll = jax.random.split(c.key, 5)

        def update(ls, k):
            k_batch, k_loss = jax.random.split(k)
            batch = self._sample(c.buffer, k_batch)
            ls, metrics, side = self.learner.update(ls, batch, k_loss)
            return ls, (metrics, batch, side)

        def learn(_):
            learner, (metrics, batches, sides) = jax.lax.scan(update, c.learner,
                                                              jax.random.split(k_upd, cfg.updates_per_round))
            last = lambda tree: jax.tree.map(lambda x: x[-1], tree)
            ctx = goals_lib.RefreshContext(learner, c.buffer, last(batches), last(sides), c.commands)
            strat = self.strategy.refresh(c.strat, ctx, k_ref, round_index)
            return learner, strat, self.watch.updated(st.monitor, metrics, cfg.updates_per_round)

        idle = (c.learner, c.strat, st.monitor)
        if learning is True or learning is False:
            learner, strat, monitor = learn(None) if learning else idle
        else:   # one compiled program serves the prefill and training (``learning`` is not batched)
            learner, strat, monitor = jax.lax.cond(learning, learn, lambda _: idle, None)
        pending = self.strategy.propose(strat, k_sel, cfg.num_envs)
        c = c._replace(learner=learner, strat=strat, key=key)
        return self.rollout(State(c, monitor), pending, k_roll, learning)

    def run_rounds(self, st: State, first_round, n, learning=True) -> State:
        """``n`` rounds (a static or traced count) from round ``first_round``; ``learning`` false for
        the prefill. ``first_round``, ``n`` and ``learning`` must not be batched over seeds (see mega)."""
        def body(i, st):
            return self.round(st, jnp.asarray(first_round, jnp.int32) + i, learning)

        return jax.lax.fori_loop(0, n, body, st)

    def evaluate(self, st: State):
        """The policy (``eval_policy``) on the easy and hard sets; returns (state, metrics, picture)."""
        cfg, task, c = self.cfg, self.task, st.carry
        key, k_eval, k_pic = jax.random.split(c.key, 3)
        n = cfg.eval_episodes
        sets, one_set = self.eval_sets, len(self.eval_sets) == 1
        goals = jnp.concatenate([
            jnp.asarray(task.eval_goals[s], jnp.float32)[np.arange(n) % len(task.eval_goals[s])] for s in sets])
        # The monitor's report first: it reads the state as training left it, as the rollouts do.
        monitor, watched, picture = self.watch.report(st.monitor, c, k_pic)
        policies = {suffix: self._eval_policy(c, kind) for suffix, kind in self.eval_policies.items()}
        # where layouts are drawn, each episode's own goal on a layout of an evaluation key (rollout)
        metrics = evaluation.policy_metrics(task, policies, sets, goals, n, k_eval)
        if one_set:
            metrics |= {"hard/" + k[len("easy/"):]: v for k, v in list(metrics.items())}
        metrics |= watched
        if one_set:
            for k in ("eval_goal_found", "eval_goals_ever"):
                metrics[f"curriculum/{k}_hard"] = metrics[f"curriculum/{k}_easy"]
        metrics["env_steps"] = c.env_steps
        return State(c._replace(key=key), monitor), metrics, picture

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

        Returns (final state, metrics) with one row per evaluation in every metric.
        """
        return self._train_from(self.fresh(key))

    def train_seeds(self, keys):
        """``jax.vmap(train)(keys)``, with the state batched before any scan (see init_seeds)."""
        return jax.vmap(self._train_from)(jax.vmap(self.fresh)(keys))

    def _train_from(self, st: State):
        st = self.prefill(st)

        def block(st, e):
            st = self.run_rounds(st, e * self.rounds_per_eval, self.rounds_per_eval)
            st, metrics, _ = self.evaluate(st)
            return st, metrics

        return jax.lax.scan(block, st, jnp.arange(self.cfg.num_evals))


class Compiled(NamedTuple):
    """The jitted pieces a driver calls, each vmapped over seeds (see ``Trainer.compiled``)."""
    fresh: Any          # keys -> state
    chunk: Any          # (state, first_round, n_rounds, learning) -> state; state donated
    after_prefill: Any  # state -> state; donated
    evaluate: Any       # state -> (state, metrics, picture); donated
    finite: Any         # state -> {what: all finite}


def _compile(trainer: Trainer) -> Compiled:
    """The driver's pieces of ``trainer``, jitted and vmapped over seeds (the runner, ``ucgr bench``
    and ``ucgr render`` use these). The state is donated: without that the old and new training state
    (mostly the replay buffer) are alive together, twice the memory. The round count and ``learning``
    are traced, so the random prefill runs through ``chunk`` too: the environment step is compiled
    once before the first update, not twice."""
    def finite(st):
        ls = st.carry.learner
        params = jax.tree.leaves((ls.critic, ls.actor, ls.log_alpha))
        return {"parameters": jnp.all(jnp.array([jnp.all(jnp.isfinite(x)) for x in params])),
                **{k: jnp.all(jnp.isfinite(v)) for k, v in st.monitor.stats.items()}}

    return Compiled(fresh=jax.jit(jax.vmap(trainer.fresh)),
                    chunk=jax.jit(jax.vmap(trainer.run_rounds, in_axes=(0, None, None, None)), donate_argnums=0),
                    after_prefill=jax.jit(jax.vmap(trainer.after_prefill), donate_argnums=0),
                    evaluate=jax.jit(jax.vmap(trainer.evaluate), donate_argnums=0),
                    finite=jax.jit(finite))


def make_train(cfg: Config, constrain_batch=None) -> Trainer:
    return Trainer(cfg, constrain_batch)

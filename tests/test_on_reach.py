"""What an agent does once its commanded goal is reached (--on-reach), staggered first episodes, and
the frontier diagnostics (commanded_reached, at_goal_share, eval_goal_found, first-found steps).

The rollouts here use a scripted policy in place of the actor, so every step's behaviour is known:
on Navix Empty it never moves (no-op actions), and the action it takes names the goal it was given.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ucgr.config import Config
from ucgr.envs.navix.registry import DONE, PICKUP
from ucgr.training.trainer import make_train

E, T = 2, 12


def _navix(**kw):
    cfg = Config(env="navix-empty", method="crl", num_envs=E, unroll_length=T, updates_per_round=1, batch_size=8, ucgr_subset=4,
                 hidden=16, layers=1, repr_dim=8, prefill_steps=24, buffer_size=256, num_evals=1, eval_episodes=2,
                 steps=24 + T * E, explore_eps=0.0, **kw)
    trainer = make_train(cfg)
    c = trainer.fresh(jax.random.PRNGKey(0))
    start = jax.vmap(trainer.task.goal_of)(c.carry.env.obs)[0]
    far = jnp.asarray(trainer.task.eval_goals["easy"][0])
    # The scripted policy stands still: DONE when commanded the start cell, PICKUP (no item: no effect) otherwise.
    trainer.learner.act = lambda actor, obs, goal, key, deterministic=False: jnp.where(
        jnp.all(goal == start, axis=-1), DONE, PICKUP)
    # env 0 is commanded the cell it stands on (reached after its first step); env 1 a goal it never reaches
    c = c._replace(carry=c.carry._replace(goal=jnp.stack([start, far])))
    return trainer, c, start, far


def _actions(trainer, c, pending):
    c = jax.jit(lambda c, p: trainer.rollout(c, p, jax.random.PRNGKey(1), True))(c, pending)
    steps = np.arange(T)
    acts = np.asarray(c.carry.buffer.action[steps, :]).reshape(T, E)
    return c, acts


def test_stay_keeps_the_reached_goal_and_counts_the_steps_on_it():
    trainer, c, start, far = _navix(on_reach="stay")
    c, acts = _actions(trainer, c, jnp.stack([far, far]))
    assert np.all(acts[:, 0] == DONE) and np.all(acts[:, 1] == PICKUP)
    assert np.array_equal(np.asarray(c.carry.goal[0]), np.asarray(start))
    assert bool(c.carry.reached[0]) and not bool(c.carry.reached[1])
    assert int(c.carry.at_goal[0]) == T and int(c.carry.at_goal[1]) == 0
    # on the goal after every step; already reached before steps 2..T: T - 1 of the 2T steps
    assert float(c.monitor.cmd.at_goal_steps) == T - 1 and float(c.monitor.cmd.steps) == E * T


def test_next_commands_the_next_proposal_right_after_the_goal_is_reached_in_that_env_only():
    trainer, c, start, far = _navix(on_reach="next")
    c, acts = _actions(trainer, c, jnp.stack([far, far]))
    # reached after step 1 (index 0): from step 2 on env 0 acts for the new goal; env 1 is untouched
    assert acts[0, 0] == DONE and np.all(acts[1:, 0] == PICKUP)
    assert np.all(acts[:, 1] == PICKUP)
    assert np.array_equal(np.asarray(c.carry.goal[0]), np.asarray(far))
    assert not bool(c.carry.reached[0]) and int(c.carry.at_goal[0]) == 0
    # the replaced goal was one command that ended, reached; it is logged as a new command
    assert float(c.monitor.cmd.ended) == 1 and float(c.monitor.cmd.ended_reached) == 1 and int(c.monitor.cmd.count) == 1
    assert float(c.monitor.cmd.at_goal_steps) == 0


def test_next_takes_one_proposal_a_round():
    trainer, c, start, far = _navix(on_reach="next")
    # the proposal is the goal just reached: taken once, then kept until the round ends
    c, acts = _actions(trainer, c, jnp.stack([start, far]))
    assert float(c.monitor.cmd.ended) == 1 and np.all(acts[:, 0] == DONE)
    assert float(c.monitor.cmd.at_goal_steps) == T - 2   # steps 3..T stand on the (second) command reached at step 2


def test_explore_acts_at_random_once_at_the_goal_in_that_env_only():
    trainer, c, start, far = _navix(on_reach="explore", go_explore=1.0)
    c, acts = _actions(trainer, c, jnp.stack([far, far]))
    # step 1: the policy (at_goal 0); from step 2, probability 1 of a uniform random action
    assert acts[0, 0] == DONE
    assert np.mean(acts[1:, 0] != DONE) > 0.5
    assert np.all(acts[:, 1] == PICKUP)        # env 1 never reached its goal: the policy throughout
    assert np.array_equal(np.asarray(c.carry.goal[0]), np.asarray(start))


def test_explore_bonus_grows_per_step_at_the_goal():
    """go_explore 0.1: the random-action probability is 0.1 x the steps spent at the goal so far."""
    trainer, c, start, far = _navix(on_reach="explore", go_explore=0.1)
    n = 64
    batched = jax.tree.map(lambda x: jnp.stack([x] * n), c)
    keys = jax.random.split(jax.random.PRNGKey(3), n)
    out = jax.jit(jax.vmap(lambda c, k: trainer.rollout(c, jnp.stack([far, far]), k, True)))(batched, keys)
    acts = np.asarray(out.carry.buffer.action[:, :T, 0])          # (n, T) env 0
    # a random action is DONE with probability 1/7; the policy's is always DONE
    not_done = np.mean(acts != DONE, axis=0)
    expected = [min(1.0, 0.1 * k) * 6 / 7 for k in range(T)]
    np.testing.assert_allclose(not_done, expected, atol=0.17)
    assert not_done[0] == 0 and not_done[-1] > not_done[2]
    assert np.all(np.asarray(out.carry.buffer.action[:, :T, 1]) == PICKUP)


def test_stagger_spreads_the_first_time_limits():
    trainer = make_train(Config(env="navix-empty", num_envs=64, stagger=True))
    t = np.asarray(trainer.fresh(jax.random.PRNGKey(0)).carry.t)
    assert t.min() >= 0 and t.max() < trainer.task.episode_length and len(np.unique(t)) > 30
    plain = make_train(Config(env="navix-empty", num_envs=64))
    assert np.all(np.asarray(plain.fresh(jax.random.PRNGKey(0)).carry.t) == 0)


def test_commanded_reached_is_the_share_of_ended_commands_that_were_achieved():
    trainer, c, start, far = _navix(on_reach="stay", episode_length=4)
    c, _ = _actions(trainer, c, jnp.stack([start, far]))
    # 12 steps of 4-step episodes: 3 ended per env; env 0's all reached, env 1's none
    assert float(c.monitor.cmd.ended) == 6 and float(c.monitor.cmd.ended_reached) == 3
    assert np.array_equal(np.asarray(c.carry.commands), [6, 3])
    _, metrics, picture = jax.jit(trainer.evaluate)(c)
    assert float(metrics["curriculum/commanded_reached"]) == pytest.approx(0.5)
    # env 0 on its goal after each step, already reached before steps 2-4 of each episode: 9 of 24
    assert float(metrics["curriculum/at_goal_share"]) == pytest.approx(9 / 24)
    # the agent never left the start: the evaluation goal was never found
    assert float(metrics["curriculum/eval_goal_found_easy"]) == 0.0
    assert float(metrics["curriculum/eval_goals_ever_easy"]) == 0.0
    assert int(c.monitor.first_found[0]) == -1


def _pointmaze():
    cfg = Config(env="pointmaze-u", method="crl", num_envs=E, unroll_length=T, updates_per_round=1, batch_size=8, ucgr_subset=4,
                 hidden=16, layers=1, repr_dim=8, prefill_steps=24, buffer_size=512, num_evals=1, eval_episodes=2,
                 steps=24 + T * E, explore_eps=0.0)
    return make_train(cfg)


def test_first_found_records_the_env_step_each_evaluation_goal_was_first_achieved():
    trainer = _pointmaze()
    task = trainer.task
    # full acceleration along +y: from the start cell (1, 1) through (1, 2) and on to (1, 3)
    trainer.learner.act = lambda actor, obs, goal, key, deterministic=False: jnp.tile(jnp.array([0.0, 1.0]),
                                                                                        (obs.shape[0], 1))
    c = trainer.fresh(jax.random.PRNGKey(0))
    roll = jax.jit(lambda c, k: trainer.rollout(c, c.carry.goal, k, True))
    for i in range(3):
        c = roll(c, jax.random.PRNGKey(i))
    found = np.asarray(c.monitor.first_found)
    goals = np.asarray(trainer.watch.found_goals)
    # from the buffer: the step after which each env was first within the radius of a goal
    nxt = np.asarray(c.carry.buffer.next_goal[:3 * T])                       # (steps, E, 2)
    for g, f in zip(goals, found):
        hit = np.linalg.norm(nxt - g[:2], axis=-1) < 0.25
        steps = np.nonzero(hit.any(axis=1))[0]
        assert f == (E * (steps[0] + 1) if len(steps) else -1)
    reached = {tuple(np.round(goals[i]).astype(int)) for i in np.nonzero(found >= 0)[0]}
    assert (1, 2) in reached and (3, 1) not in reached


def test_eval_goal_found_is_the_share_of_stored_states_at_an_evaluation_goal():
    from ucgr.crl import buffer as replay

    trainer = _pointmaze()
    c = trainer.fresh(jax.random.PRNGKey(0))
    hard = np.asarray(trainer.task.eval_goals["hard"][0])[:2]
    start = np.asarray(trainer.task.start_xy)
    # 20 steps of both envs: a quarter of the stored states on a hard goal, the rest at the start
    pos = np.array([hard if (k % 4 == 0) else start for k in range(20)], np.float32)
    obs = np.concatenate([pos, np.zeros_like(pos)], -1)
    obs = jnp.asarray(np.stack([obs, obs], 1))                               # (20, E, 4)
    buf = replay.insert(c.carry.buffer, obs, jnp.zeros((20, E, 2)), obs[..., :2], jnp.zeros((20, E), jnp.int32))
    _, metrics, _ = jax.jit(trainer.evaluate)(c._replace(carry=c.carry._replace(buffer=buf)))
    assert float(metrics["curriculum/eval_goal_found_hard"]) == pytest.approx(0.25, abs=0.04)
    # every hard goal is also an easy (G-cell) goal; the start cell is not a goal cell
    assert float(metrics["curriculum/eval_goal_found_easy"]) == pytest.approx(0.25, abs=0.04)


def test_summary_records_first_found_steps(tmp_path, tiny_cfg):
    """summary.json's eval_goal_first_found: per set and seed, the env step at which each evaluation
    goal was first achieved (None: never), the same record as the rows' eval_goals_ever share at every
    evaluation (a goal counts there from the step it was found). Here some are found (seed 1 of the
    tiny point-maze run finds easy and hard goals within its 768 steps), others not."""
    import json

    from ucgr.training.driver import run

    res = run(tiny_cfg, seeds=[0, 1], progress=False, run_dir=tmp_path / "r")
    summary = json.loads((res.run_dir / "summary.json").read_text())
    found = summary["eval_goal_first_found"]
    assert set(found) == {"easy", "hard"} and all(set(found[s]) == {"0", "1"} for s in found)
    steps = [v for s in found for seed in found[s].values() for v in seed]
    assert any(v is not None for v in steps) and None in steps   # something to check either way
    E = tiny_cfg.num_envs
    for row in res.rows:
        for st in ("easy", "hard"):
            first = found[st][str(row["seed"])]
            assert all(v is None or (0 < v <= res.rows[-1]["env_steps"] and v % E == 0) for v in first)
            ever = sum(v is not None and v <= row["env_steps"] for v in first) / len(first)
            assert row[f"curriculum/eval_goals_ever_{st}"] == pytest.approx(ever), (row["eval"], st, first)
    row = res.rows[-1]
    for k in ("commanded_reached", "at_goal_share", "eval_goal_found_easy", "eval_goal_found_hard"):
        assert 0.0 <= row[f"curriculum/{k}"] <= 1.0

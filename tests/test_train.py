"""The compiled loop: vmapped seeds equal seeds run one by one, every strategy trains, metrics."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ucgr import envs
from ucgr.training.evaluate import episode_metrics, rollout
from ucgr.training.trainer import make_train


def _leaves(tree):
    return [np.asarray(x) for x in jax.tree.leaves(tree)]


@pytest.mark.parametrize("method", ["crl", "ucgr", "mega"])
def test_two_vmapped_seeds_train_and_match_sequential(tiny_cfg, method):
    trainer = make_train(tiny_cfg.replace(method=method))
    train = jax.jit(trainer.train)
    keys = jnp.stack([jax.random.PRNGKey(0), jax.random.PRNGKey(1)])
    carry_v, metrics_v = jax.jit(trainer.train_seeds)(keys)
    assert metrics_v["easy/success"].shape == (2, tiny_cfg.num_evals)
    assert np.all(np.isfinite(np.asarray(metrics_v["train/critic_loss"])))
    assert int(carry_v.carry.learner.critic_opt[0].count[0]) == trainer.total_rounds * tiny_cfg.updates_per_round
    for i in range(2):
        carry_i, metrics_i = train(keys[i])
        for a, b in zip(_leaves(carry_i.carry.learner.critic), _leaves(jax.tree.map(lambda x: x[i], carry_v.carry.learner.critic))):
            np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-5)
        for a, b in zip(_leaves(carry_i.carry.learner.actor), _leaves(jax.tree.map(lambda x: x[i], carry_v.carry.learner.actor))):
            np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-5)
    # the two seeds are different runs
    w0, w1 = (np.asarray(jax.tree.leaves(carry_v.carry.learner.critic)[0][i]) for i in range(2))
    assert not np.allclose(w0, w1)


def test_episode_metrics_on_scripted_trajectories():
    # 2 episodes of 4 steps: the first at the goal on steps 2 and 3, the second never
    succ = jnp.array([[0, 0], [1, 0], [1, 0], [0, 0]], bool)
    dist = jnp.array([[2.0, 4.0], [0.1, 4.0], [0.0, 3.0], [1.0, 3.0]])
    m = episode_metrics(succ, dist)
    assert float(m["success"]) == pytest.approx(0.5)
    assert float(m["maintenance"]) == pytest.approx((2 / 4 + 0) / 2)
    assert float(m["distance"]) == pytest.approx(((2 + 0.1 + 0 + 1) / 4 + (4 + 4 + 3 + 3) / 4) / 2)


def test_metrics_of_scripted_policies_in_the_maze():
    task = envs.make("pointmaze-u")
    T = task.episode_length
    start = jnp.asarray(task.start_xy)[None]
    far = jnp.asarray(task.eval_goals["hard"][:1])
    goals = jnp.concatenate([start, far])
    still = lambda obs, g, k: jnp.zeros((obs.shape[0], 2))
    succ, dist, _ = rollout(task, still, goals, jax.random.PRNGKey(0))
    assert succ.shape == (T, 2)
    m0 = episode_metrics(succ[:, :1], dist[:, :1])
    m1 = episode_metrics(succ[:, 1:], dist[:, 1:])
    # standing still at the start: at the start goal all the time, never at the far goal
    assert float(m0["success"]) == 1.0 and float(m0["maintenance"]) == 1.0
    assert float(m0["distance"]) < 0.15
    assert float(m1["success"]) == 0.0 and float(m1["maintenance"]) == 0.0
    assert float(m1["distance"]) == pytest.approx(float(jnp.linalg.norm(far - start)), abs=0.15)


def test_runner_writes_run_directory(tiny_cfg, tmp_path):
    from ucgr.training.driver import run

    res = run(tiny_cfg.replace(method="ucgr"), progress=False, run_dir=tmp_path / "run")
    d = res.run_dir
    for f in ("config.json", "metrics.csv", "metrics.jsonl", "params.msgpack", "summary.json"):
        assert (d / f).is_file(), f
    lines = (d / "metrics.csv").read_text().splitlines()
    assert len(lines) == 1 + tiny_cfg.num_evals
    # config.json keeps the settings as given and records the update ratio they resolved to
    import json

    saved = json.loads((d / "config.json").read_text())
    steps_per_update = tiny_cfg.num_envs * tiny_cfg.unroll_length / tiny_cfg.updates_per_round
    assert saved["resolved"]["env_steps_per_update"] == steps_per_update
    assert saved["resolved"]["eval_policy"] == "greedy" and saved["eval_policy"] is None
    assert json.loads((d / "summary.json").read_text())["env_steps_per_update"] == steps_per_update
    assert len(list((d / "curriculum").glob("eval_*.png"))) == tiny_cfg.num_evals
    from ucgr.runs.frames import curriculum_gif

    assert curriculum_gif(d).is_file()
    # params.msgpack reloads into a fresh learner state: the trained networks, not the fresh ones
    from ucgr.runs.checkpoint import load_params, save_params as _save_params

    fresh = jax.vmap(make_train(tiny_cfg.replace(method="ucgr")).fresh)(jnp.stack([jax.random.PRNGKey(5)]))
    got = load_params(d / "params.msgpack", fresh.carry.learner)
    assert not np.allclose(_leaves(got.critic)[0], _leaves(fresh.carry.learner.critic)[0])
    _save_params(tmp_path / "again.msgpack", got)
    assert (tmp_path / "again.msgpack").read_bytes() == (d / "params.msgpack").read_bytes()


def test_a_run_too_big_for_memory_is_refused_before_compiling(tiny_cfg, tmp_path, monkeypatch):
    import pytest

    from ucgr.training import driver as drive

    from ucgr.training import driver as runner
    from ucgr.errors import ConfigError

    monkeypatch.setattr(drive, "physical_memory", lambda: 1 << 10)   # a 1 KiB machine
    with pytest.raises(ConfigError, match="lower --buffer-size"):
        runner.run(tiny_cfg, progress=False, run_dir=tmp_path / "r")
    assert not (tmp_path / "r" / "metrics.csv").exists()


def test_update_ratio_defaults_follow_the_task_family():
    """--updates-per-round left unset takes its family's default; the paper scale of every suite
    runs JaxGCRL's ratio (one update per 16 env steps); a value given is kept."""
    from ucgr.sweep import suites
    from ucgr.envs import registry as tasks
    from ucgr.config import Config, ratio_text, resolve

    # the README's table of defaults: "point maze 16, ant 256, Navix 64"; the paper scale 1 per 16
    for env, discrete, n in (("pointmaze-u", False, 16), ("antmaze-u", False, 256), ("navix-empty", True, 64)):
        cfg = resolve(Config(env=env), discrete)
        assert cfg.updates_per_round == n, env
        assert resolve(Config(env=env, updates_per_round=3), discrete).updates_per_round == 3
    assert ratio_text(resolve(Config(env="pointmaze-u", updates_per_round=64), False)).endswith(
        "1 update per 64 env steps")
    for suite in suites.SUITES.values():
        for env in suite.tasks:
            paper = resolve(Config(env=env, **suite.scale("paper").settings), tasks.is_discrete(env))
            assert paper.steps_per_round / paper.updates_per_round == 16, env


def test_number_of_environments_follows_the_task_family():
    """--num-envs unset: 64 on Navix (measured: crl learns DoorKey there), 256 elsewhere, before and
    after resolving (the derived sizes need no resolving); a value given is kept; the 1/16 ratio
    of Navix holds at its default."""
    from ucgr.config import Config, resolve

    for env, discrete, n in (("pointmaze-u", False, 256), ("antmaze-u", False, 256), ("navix-empty", True, 64)):
        raw = Config(env=env)
        assert raw.num_envs is None and raw.n_envs == n and raw.steps_per_round == n * raw.unroll_length
        assert resolve(raw, discrete).num_envs == n
        assert resolve(Config(env=env, num_envs=8), discrete).num_envs == 8
    navix = resolve(Config(env="navix-doorkey"), True)
    assert navix.steps_per_round / navix.updates_per_round == 16


def test_goal_diversity_of_scripted_commands():
    """distinct_goals and top_goal_share on a hand-counted list: goals a, a, a, b, c, b (6 commands,
    3 distinct, the most common 3 of 6), with two unused slots holding a fourth goal."""
    from ucgr.training.diagnostics import goal_diversity

    a, b, c, d = [0.0, 1.0], [2.0, 1.0], [1.0, 2.0], [5.0, 5.0]
    goals = jnp.array([a, a, a, b, c, b, d, d])
    valid = jnp.array([1, 1, 1, 1, 1, 1, 0, 0], bool)
    distinct, top = goal_diversity(goals, valid)
    assert float(distinct) == 3 and float(top) == pytest.approx(0.5)
    distinct, top = goal_diversity(goals, jnp.zeros(8, bool))
    assert float(distinct) == 0 and float(top) == 0


def test_curriculum_diversity_of_a_run(tiny_cfg):
    """crl on pointmaze-u commands goals uniformly from its 6-cell easy set (8-step episodes, so that
    episodes start in every interval): every logged command is one of the 6, the metrics count the
    distinct ones of the log exactly, and the log's most common goal has the share reported."""
    trainer = make_train(tiny_cfg.replace(episode_length=8))
    c, metrics = jax.jit(trainer.train)(jax.random.PRNGKey(0))
    distinct = np.asarray(metrics["curriculum/distinct_goals"])
    top = np.asarray(metrics["curriculum/top_goal_share"])
    # the last interval's commands, from the carry's ring (the evaluation resets only the count)
    n = int(np.asarray(metrics["curriculum/goals_commanded"])[-1])
    assert n >= 16
    ring = np.asarray(c.monitor.cmd.goals)[(int(c.monitor.cmd.ptr) - 1 - np.arange(n)) % len(c.monitor.cmd.goals)]
    easy = np.asarray(trainer.task.eval_goals["easy"])
    assert all(any(np.array_equal(g, e) for e in easy) for g in ring)
    _, counts = np.unique(ring, axis=0, return_counts=True)
    assert distinct[-1] == len(counts) >= 2
    assert top[-1] == pytest.approx(counts.max() / n)


def test_a_run_whose_checkpoints_cannot_fit_on_disk_is_refused_before_compiling(tiny_cfg, tmp_path, monkeypatch):
    """The run folder's free space must hold --keep-checkpoints checkpoints and the one being written
    (each the size of the training state); otherwise one ConfigError naming the sizes, no rows."""
    import shutil
    from collections import namedtuple

    import pytest

    from ucgr.training import driver as runner
    from ucgr.errors import ConfigError

    usage = namedtuple("usage", "total used free")
    monkeypatch.setattr(shutil, "disk_usage", lambda p: usage(1 << 30, 1 << 30, 1 << 10))   # 1 KiB free
    with pytest.raises(ConfigError, match=r"not enough disk for the checkpoints: checkpoints: .* each, 2 kept"):
        runner.run(tiny_cfg, progress=False, run_dir=tmp_path / "r")
    assert not (tmp_path / "r" / "metrics.csv").exists()


@pytest.mark.parametrize("method", ["crl", "ucgr", "mega"])
def test_first_training_episodes_command_prefill_goals(tiny_cfg, method):
    """After the prefill, ucgr and mega command achieved goals of the prefill, crl its desired
    goals; none commands the start state the envs began with."""
    from ucgr.training.trainer import make_train

    trainer = make_train(tiny_cfg.replace(method=method))
    c = jax.jit(trainer.init)(jax.random.PRNGKey(0))
    goal = np.asarray(c.carry.goal)
    if method == "crl":
        source = np.asarray(trainer.task.eval_goals["easy"])
    else:
        source = np.asarray(c.carry.buffer.next_goal).reshape(-1, goal.shape[-1])
    hit = (np.abs(goal[:, None, :] - source[None]).max(-1) == 0).any(1)
    assert hit.all()
    start = np.asarray(trainer.task.goal_of(trainer.task.reset(jax.random.PRNGKey(0)).obs))
    assert np.linalg.norm(goal - start, axis=-1).mean() > 0.1


def test_the_driver_matches_the_pure_train_function(tiny_cfg, tmp_path):
    """The command-line driver (prefill through the training program, learning traced) and the
    pure ``train(key)`` give the same rows: same draws, same updates."""
    from ucgr.training.driver import run

    cfg = tiny_cfg.replace(method="mega")
    res = run(cfg, progress=False, run_dir=tmp_path / "run")
    trainer = make_train(cfg)
    _, metrics = jax.jit(trainer.train_seeds)(jnp.stack([jax.random.PRNGKey(cfg.seed)]))
    for e, row in enumerate(res.rows):
        assert row["env_steps"] == int(metrics["env_steps"][0, e])
        for k in ("train/critic_loss", "train/actor_loss", "easy/success", "curriculum/distinct_goals"):
            np.testing.assert_allclose(row[k], float(metrics[k][0, e]), rtol=1e-4, atol=1e-6, err_msg=k)


def test_the_python_api_train_stays_a_function_after_the_loop_is_imported():
    """``ucgr.train(cfg)`` is the README's API; no submodule of that name may shadow it."""
    import ucgr
    import ucgr.training.trainer  # noqa: F401
    import ucgr.training.driver  # noqa: F401

    assert callable(ucgr.train) and ucgr.train.__module__ == "ucgr"


@pytest.mark.parametrize("env", ["pointmaze-u", "navix-fourrooms"])
def test_start_distance_correlation_is_known_on_a_layout(tiny_cfg, env):
    """curriculum/score_start_dist_corr on a pool of one goal per reachable cell scored by its
    shortest-path distance from the start: +1; scored by minus that distance: -1; by a score that
    ignores distance (the cells' order along the grid, shuffled): near 0."""
    import jax
    import jax.numpy as jnp

    from ucgr.training import diagnostics
    from ucgr.training.trainer import make_train

    tr = make_train(tiny_cfg.replace(env=env, method="ucgr"))
    lay, size = tr.task.layout, tr.task.cell_size
    dist = lay.bfs_distance()
    cells = [(i, j) for i in range(lay.height) for j in range(lay.width) if dist[i, j] >= 0]
    xy = jnp.asarray([(i * size, j * size) for i, j in cells], jnp.float32)
    goals = jax.vmap(tr.task.xy_to_goal)(xy)
    d = jnp.asarray([dist[c] for c in cells], jnp.float32)
    c = tr.fresh(jax.random.PRNGKey(0))
    achieved = goals[:8]
    got = {}
    for name, scores in (("far high", d), ("far low", -d),
                         ("unrelated", jax.random.permutation(jax.random.PRNGKey(1), d))):
        pool = c.carry.strat._replace(goals=goals, scores=scores)
        got[name] = float(tr.watch.frontier(c.carry._replace(strat=pool), achieved, jax.random.PRNGKey(2))["start_corr"])
    assert got["far high"] == pytest.approx(1.0) and got["far low"] == pytest.approx(-1.0), got
    assert abs(got["unrelated"]) < 0.5, got

"""Learning outcomes within a step budget (not timings).

The CI check: of three `ucgr` seeds on navix-empty (8x8) at least two end at success >= 0.9
within 60k steps. The slow checks: the same for `crl`, the `achieved` control on navix-empty,
`crl` on pointmaze-u reaching half its easy goals in 1M steps and 0.8 in 4M, ten ucgr seeds on
navix-empty, `crl` on DoorKey-5x5's drawn layouts (two of three seeds at 0.9 within 600k steps), and
`crl` moving the ant toward AntMaze-U's easy goals in 2M steps. Each trains through `ucgr train` in a process of its own, compiled as a user's run is.
"""

import json
import subprocess
import sys

import pytest

from ucgr.runs.files import MetricsWriter


def train(tmp_path, env_vars, seeds: int = 1, **settings) -> list[dict]:
    """`ucgr train` with these settings in a process of its own, compiled as a user's run is (this
    test session's quick-compile variables left out: they change XLA's code and its rounding).
    Returns the run's metric rows (one per evaluation and seed)."""
    settings_file = tmp_path / "settings.json"
    settings_file.write_text(json.dumps(settings))
    run_dir = tmp_path / "run"
    subprocess.run([sys.executable, "-m", "ucgr.cli", "train", "--config", str(settings_file), "--num-seeds",
                    str(seeds), "--run-dir", str(run_dir), "--quiet"], env=env_vars, check=True)
    return MetricsWriter(run_dir).read()


# Slow (about 140 s beside the suite): at half the steps seed 0 falls short (benchmarks/data/learning-checks.md).
@pytest.mark.slow
def test_crl_learns_pointmaze_u_in_1m_steps(tmp_path, user_environ):
    """`crl` on pointmaze-u, one seed, 1M env steps at the defaults: half the easy goals or more at
    the last of 4 evaluations (the cpu suite's panel ends at 0.67 after 2M, 3 seeds)."""
    rows = train(tmp_path, user_environ, env="pointmaze-u", method="crl", steps=1_000_000, num_evals=4, seed=0)
    assert rows[-1]["easy/success"] >= 0.5, rows[-1]


@pytest.mark.slow
def test_documented_budget_pointmaze_u(tmp_path, user_environ):
    """`crl` on pointmaze-u at 4M steps (twice the cpu suite's 2M) reaches 0.8 of the easy goals."""
    rows = train(tmp_path, user_environ, env="pointmaze-u", method="crl", steps=4_000_000, seed=0)
    assert rows[-1]["easy/success"] >= 0.8, rows[-1]


# crl's is slow: CI keeps ucgr's, the one learning check that fits its 10 minutes.
@pytest.mark.parametrize("method", [pytest.param("crl", marks=pytest.mark.slow), "ucgr"])
def test_navix_empty_three_seeds_at_the_defaults(tmp_path, user_environ, method):
    """At the defaults (64 environments, compact input, 1 update per 16 env steps, sampled
    evaluation), three seeds vmapped in one run: at least two end at success >= 0.9 on navix-empty
    (8x8) within 60k steps per seed. Measured for ucgr at this budget, seeds 0-11 vmapped: 11 at 0.9
    or more, seed 11 at 0.69; at 40k only 10, seeds 1 and 2 among the others
    (benchmarks/data/learning-checks.md)."""
    rows = train(tmp_path, user_environ, seeds=3, env="navix-empty", method=method, steps=60_000, num_evals=2,
                 eval_episodes=16)
    last = {r["seed"]: r["easy/success"] for r in rows if r["eval"] == 2}
    assert len(last) == 3 and sum(v >= 0.9 for v in last.values()) >= 2, last


# Slow (about 200 s beside the suite): CI keeps one learning check, ucgr's on navix-empty, within 10 minutes.
@pytest.mark.slow
def test_achieved_control_learns_navix_empty(tmp_path, user_environ):
    """The control (uniform achieved goals), three seeds vmapped at the defaults: at least two end at
    success >= 0.9 on navix-empty within 80k steps per seed. Measured at 80k: seeds 0-2 all at 1.00,
    seeds 10-12 at 1.00, 1.00 and 0.375 (a uniform achieved goal reaches the far corner later on some
    seeds than MinLSE's)."""
    rows = train(tmp_path, user_environ, seeds=3, env="navix-empty", method="achieved", steps=80_000, num_evals=2,
                 eval_episodes=16)
    last = {r["seed"]: r["easy/success"] for r in rows if r["eval"] == 2}
    assert len(last) == 3 and sum(v >= 0.9 for v in last.values()) >= 2, last


# Slow (114 s on the 2 shared cores): no other test trains mega to a learning outcome.
@pytest.mark.slow
def test_mega_learns_navix_empty(tmp_path, user_environ):
    """`mega` at the defaults, three seeds vmapped: at least two end at success >= 0.9 on navix-empty
    within 80k steps per seed (the budget of the achieved-goal control above)."""
    rows = train(tmp_path, user_environ, seeds=3, env="navix-empty", method="mega", steps=80_000, num_evals=2,
                 eval_episodes=16)
    last = {r["seed"]: r["easy/success"] for r in rows if r["eval"] == 2}
    assert len(last) == 3 and sum(v >= 0.9 for v in last.values()) >= 2, last


# Slow (about 40 min on 2 shared cores): the one random-layout check (benchmarks/data/learning-checks.md).
@pytest.mark.slow
def test_crl_learns_doorkey_5x5_on_layouts_it_never_saw(tmp_path, user_environ):
    """`crl` on navix-doorkey-5x5 with a new layout every episode (the default), three seeds vmapped at
    the defaults, 600k steps per seed: at least two end at success >= 0.9 on evaluation layouts drawn
    from keys no training episode used. Measured with the one-hot input, the default before
    ``view``: 1.00 for all three from 502k steps on; at 407k two of three (1.00, 1.00, 0.73); at
    311k none (0.80, 0.64, 0.61)."""
    rows = train(tmp_path, user_environ, seeds=3, env="navix-doorkey-5x5", method="crl", steps=600_000,
                 num_evals=6, eval_episodes=64)
    last = {r["seed"]: r["easy/success"] for r in rows if r["eval"] == 6}
    assert len(last) == 3 and sum(v >= 0.9 for v in last.values()) >= 2, last


@pytest.mark.slow
def test_ucgr_navix_empty_ten_seeds(tmp_path, user_environ):
    """Ten ucgr seeds at the defaults, vmapped: at least nine end at success >= 0.9 (150k steps)."""
    rows = train(tmp_path, user_environ, seeds=10, env="navix-empty", method="ucgr", steps=150_000, num_evals=3,
                 eval_episodes=32)
    last = {r["seed"]: r["easy/success"] for r in rows if r["eval"] == 3}
    assert sum(v >= 0.9 for v in last.values()) >= 9, last


@pytest.mark.slow
def test_crl_moves_the_ant_toward_the_easy_goals(tmp_path, user_environ):
    """AntMaze-U, sub-state goals, `crl` at the defaults, two seeds vmapped, 2M env steps each
    (about 30 minutes here): every seed's mean x-y distance to the easy goals is at least 0.7 m below
    a standing ant's (8.2 m: the ant stays near its start), and some easy goal is reached. At 2M the
    5M runs in docs/figures/antmaze-u-5m (one seed each) were at 6.38 m (crl) and 6.60 m (ucgr)."""
    import numpy as np

    from ucgr.envs import make

    task = make("antmaze-u")
    standing = float(np.mean(np.linalg.norm(np.asarray(task.eval_goals["easy"])[:, :2] - task.start_xy, axis=1)))
    rows = train(tmp_path, user_environ, seeds=2, env="antmaze-u", goal="substate", method="crl",
                 steps=2_000_000, num_evals=4, eval_episodes=32)
    last = [r for r in rows if r["eval"] == 4]
    assert len(last) == 2, last
    assert all(r["easy/distance"] <= standing - 0.7 for r in last), (standing, last)
    assert np.mean([r["easy/success"] for r in last]) > 0, last

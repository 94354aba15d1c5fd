"""Goal strategies: MinLSE picks the least reachable column, subsets differ, MEGA finds outliers,
the JAX KDE matches scikit-learn's."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ucgr.crl import buffer as replay
from ucgr.goals import kde, select
from ucgr.goals.minlse import minlse_scores


def test_minlse_returns_column_of_lowest_logsumexp():
    rng = np.random.default_rng(0)
    logits = rng.normal(size=(8, 8)).astype(np.float32)
    logits[:, 5] -= 4.0  # goal 5 is the least reachable from every (s, a)
    from ucgr.crl import losses

    _, aux = losses.infonce_loss(jnp.asarray(logits), 0.1)
    goals = jnp.arange(8, dtype=jnp.float32)[:, None]
    chosen = select(goals, aux["column_lse"], jax.random.PRNGKey(0), num_envs=1, subset=10_000)
    assert float(chosen[0, 0]) == 5.0
    col = np.log(np.exp(logits).sum(0))
    assert int(np.argmin(col)) == 5
    np.testing.assert_allclose(aux["column_lse"], col, rtol=1e-5)


def test_minlse_scores_are_column_logsumexps():
    sa = jnp.array([[0.0, 1.0], [1.0, 0.0], [2.0, 2.0]])
    g = jnp.array([[0.0, 0.0], [5.0, 5.0]])
    s = minlse_scores(sa, g, "dot")
    np.testing.assert_allclose(s, [np.log(3.0), np.log(np.exp(5) + np.exp(5) + np.exp(20))], rtol=1e-5)


def test_per_environment_subsets_give_different_goals():
    goals = jnp.arange(256, dtype=jnp.float32)[:, None]
    scores = jnp.asarray(np.random.default_rng(1).permutation(256), jnp.float32)
    chosen = np.asarray(select(goals, scores, jax.random.PRNGKey(0), num_envs=64, subset=16))[:, 0]
    assert len(np.unique(chosen)) > 20, "parallel environments all chase the same goal"
    # each choice is the argmin of some subset: never among the 16 highest-scored goals of 256
    assert np.all(np.asarray(scores)[chosen.astype(int)] < 240)


def test_crl_pool_is_uniform_over_desired():
    goals = jnp.arange(6, dtype=jnp.float32)[:, None]
    chosen = np.asarray(select(goals, jnp.zeros(6), jax.random.PRNGKey(0), 60_000, 1))[:, 0]
    np.testing.assert_allclose(np.bincount(chosen.astype(int)) / 60_000, 1 / 6, atol=0.01)


def test_kde_matches_scikit_learn():
    sklearn = pytest.importorskip("sklearn.neighbors")
    rng = np.random.default_rng(0)
    data = rng.normal(size=(500, 3)) * [1.0, 5.0, 0.2] + [2.0, -1.0, 0.0]
    query = rng.normal(size=(50, 3)) * [1.0, 5.0, 0.2] + [2.0, -1.0, 0.0]
    mean, std = data.mean(0), data.std(0)
    ref = sklearn.KernelDensity(bandwidth=0.1, kernel="gaussian").fit((data - mean) / std)
    expected = ref.score_samples((query - mean) / std)
    k = kde.fit(jnp.asarray(data, jnp.float32), 0.1)
    got = np.asarray(kde.log_density(k, jnp.asarray(query, jnp.float32)), np.float64)
    # In float32 (the training dtype) squared distances of standardised goals divided by h^2 = 0.01
    # lose ~1e-4 relative; the float64 test below holds the implementation to 1e-5.
    np.testing.assert_allclose(got, expected, rtol=2e-4)


def test_kde_matches_scikit_learn_float64():
    sklearn = pytest.importorskip("sklearn.neighbors")
    jax.config.update("jax_enable_x64", True)
    try:
        rng = np.random.default_rng(1)
        data = rng.normal(size=(300, 2))
        query = rng.normal(size=(40, 2))
        mean, std = data.mean(0), data.std(0)
        expected = sklearn.KernelDensity(bandwidth=0.1).fit((data - mean) / std).score_samples((query - mean) / std)
        k = kde.fit(jnp.asarray(data), 0.1)
        k = k._replace(std=jnp.asarray(std))  # without the float32 epsilon guard
        got = np.asarray(kde.log_density(k, jnp.asarray(query)))
        np.testing.assert_allclose(got, expected, atol=1e-5)
    finally:
        jax.config.update("jax_enable_x64", False)


def _mega(buf_goals, num_envs=32, **kw):
    """A MEGA strategy on pointmaze-u and a context whose buffer holds exactly ``buf_goals``."""
    from ucgr import envs
    from ucgr.config import Config
    from ucgr.crl.learner import Learner
    from ucgr.goals import RefreshContext, mega

    pts = jnp.asarray(buf_goals, jnp.float32)
    buf = replay.init(len(pts), 1, 4, 2, 2, False)
    buf = buf._replace(next_goal=pts[:, None, :], count=jnp.asarray(len(pts), jnp.int32))
    cfg = Config(method="mega", num_envs=num_envs, **{"mega_kde_samples": 2000, "mega_candidates": 500, **kw})
    task = envs.make("pointmaze-u")
    learner = Learner(cfg, task)
    strat = mega.make(cfg, task, learner)
    state = strat.init(jax.random.PRNGKey(0), jnp.zeros((4, 2)))
    return strat, state, RefreshContext(learner.init(jax.random.PRNGKey(0)), buf, None, None)


def _cluster_and_outliers():
    rng = np.random.default_rng(0)
    cluster = rng.normal(size=(2000, 2)) * 0.05 + [1.0, 1.0]
    outliers = np.array([[3.0, 3.0], [1.0, 3.0], [3.0, 1.0]])
    return np.concatenate([cluster, outliers]), outliers


def test_mega_returns_an_outlier():
    """A buffer of achieved goals: a dense cluster and a few outliers; MEGA commands an outlier."""
    pts, outliers = _cluster_and_outliers()
    strat, state, ctx = _mega(pts)
    state = jax.jit(strat.refresh)(state, ctx, jax.random.PRNGKey(1), 0)
    chosen = np.asarray(strat.propose(state, jax.random.PRNGKey(2), 32))
    is_outlier = np.min(np.linalg.norm(chosen[:, None] - outliers[None], axis=-1), axis=1) < 1e-5
    # with 500 candidates out of 2003, an outlier is among them with probability ~0.53 per env
    assert is_outlier.mean() > 0.3
    far = np.linalg.norm(chosen - [1.0, 1.0], axis=-1)
    assert np.all(far[~is_outlier] > 0.1), "non-outlier choices should be at the cluster's fringe"


def test_mega_candidates_are_drawn_afresh_for_each_environment():
    """Two environments starting episodes in the same step: independently drawn candidates."""
    pts, _ = _cluster_and_outliers()
    strat, state, ctx = _mega(pts, num_envs=8, mega_candidates=50)
    state = jax.jit(strat.refresh)(state, ctx, jax.random.PRNGKey(1), 0)
    cand = np.asarray(state.goals)                      # (E, C, D)
    assert cand.shape == (8, 50, 2)
    for a in range(8):
        for b in range(a + 1, 8):
            shared = np.isin(cand[a, :, 0], cand[b, :, 0]).mean()
            assert shared < 0.2, f"envs {a} and {b} share {shared:.0%} of their candidates"
    chosen = np.asarray(strat.propose(state, jax.random.PRNGKey(2), 8))
    assert len(np.unique(chosen[:, 0])) > 1


def test_mega_refits_at_its_cadence_and_not_otherwise():
    pts, _ = _cluster_and_outliers()
    strat, state, ctx = _mega(pts, num_envs=4, mega_candidates=16, mega_kde_samples=64, mega_refit_every=3)
    refresh = jax.jit(strat.refresh)
    fitted = []
    for r in range(7):
        state = refresh(state, ctx, jax.random.PRNGKey(10 + r), r)
        fitted.append((np.asarray(state.kde.data), np.asarray(state.goals)))
    changed = [not np.array_equal(fitted[r][0], fitted[r - 1][0]) for r in range(1, 7)]
    assert changed == [False, False, True, False, False, True]
    redrawn = [not np.array_equal(fitted[r][1], fitted[r - 1][1]) for r in range(1, 7)]
    assert redrawn == changed


def test_mega_default_cadence_is_once_per_episode():
    from ucgr import envs
    from ucgr.config import Config
    from ucgr.goals.mega import refit_every

    task = envs.make("pointmaze-u")   # 70-step episodes
    assert refit_every(Config(method="mega", unroll_length=16), task) == 4
    assert refit_every(Config(method="mega", unroll_length=16, mega_refit_every=1), task) == 1


def test_q_cutoff_drops_the_least_reachable_fraction_of_each_row():
    from ucgr.goals.mega import q_cut

    q = jnp.array([[5.0, 1.0, 3.0, 2.0, 4.0], [0.0, 9.0, 8.0, 7.0, 6.0]])
    cut = np.asarray(q_cut(q, 0.4))
    assert np.array_equal(cut, [[False, True, False, True, False], [True, False, False, False, True]])
    assert not np.asarray(q_cut(q, 0.1)).any()     # 0.1 of 5 candidates: none dropped
    # MEGA never chooses a dropped candidate, even the lowest-density one
    from ucgr.goals.mega import CUT

    pts, outliers = _cluster_and_outliers()
    strat, state, ctx = _mega(pts, num_envs=4, mega_q_cutoff=0.5, mega_candidates=64)
    state = jax.jit(strat.refresh)(state, ctx, jax.random.PRNGKey(1), 0)
    scores = np.asarray(state.scores)
    assert (scores > CUT / 2).sum(axis=1).tolist() == [32] * 4
    chosen = np.argmin(scores, axis=1)
    assert np.all(scores[np.arange(4), chosen] < CUT / 2)


def test_adaptive_cutoff_follows_the_intrinsic_success_rate():
    """mrl's rule in quantile terms: after 10 or more ended commands, >= 0.7 reached cuts a step less,
    <= 0.3 a step more (never above the start), in between no change; fewer than 10: wait."""
    from ucgr.goals.mega import adapt

    seen = jnp.zeros(2)
    step = lambda cut, ended, reached: [float(x) for x in jax.tree.leaves(
        adapt(jnp.float32(cut), seen, jnp.array([ended, reached], jnp.float32), 0.1, 0.5))[:1]][0]
    assert step(0.5, 10, 8) == pytest.approx(0.4)        # easy: farther goals allowed
    assert step(0.3, 10, 2) == pytest.approx(0.4)        # hard: cut more
    assert step(0.5, 10, 0) == pytest.approx(0.5)        # never above the start
    assert step(0.0, 20, 20) == pytest.approx(0.0)       # never below 0
    assert step(0.3, 10, 5) == pytest.approx(0.3)        # in between
    assert step(0.3, 9, 9) == pytest.approx(0.3)         # too few episodes yet
    cut, seen2 = adapt(jnp.float32(0.3), seen, jnp.array([9.0, 9.0]), 0.1, 0.5)
    assert np.array_equal(np.asarray(seen2), [0, 0])     # the window goes on
    cut, seen2 = adapt(jnp.float32(0.3), seen, jnp.array([12.0, 1.0]), 0.1, 0.5)
    assert np.array_equal(np.asarray(seen2), [12, 1])    # a new window starts


def test_whole_batch_subset_commands_the_single_argmin_to_every_env():
    """--ucgr-subset equal to the batch: Algorithm 1's one g* for every env that resets."""
    from ucgr import envs
    from ucgr.config import Config
    from ucgr.crl.learner import Learner
    from ucgr.goals import make

    cfg = Config(method="ucgr", ucgr_subset=256, batch_size=256)
    task = envs.make("pointmaze-u")
    strat = make(cfg, task, Learner(cfg, task))
    goals = jnp.asarray(np.random.default_rng(0).normal(size=(256, 2)), jnp.float32)
    scores = jnp.asarray(np.random.default_rng(1).normal(size=256), jnp.float32)
    from ucgr.goals.minlse import Pool

    chosen = np.asarray(strat.propose(Pool(goals, scores, jnp.zeros((256, 4))), jax.random.PRNGKey(0), 64))
    assert np.all(chosen == np.asarray(goals)[int(np.argmin(scores))])
    # at the default subset the envs spread over many goals
    cfg16 = Config(method="ucgr")
    s16 = make(cfg16, task, Learner(cfg16, task))
    spread = np.asarray(s16.propose(Pool(goals, scores, jnp.zeros((256, 4))), jax.random.PRNGKey(0), 64))
    assert len(np.unique(spread[:, 0])) > 10


def test_rank_correlation_matches_scipy_with_ties():
    stats = pytest.importorskip("scipy.stats")
    from ucgr.training.diagnostics import rank_correlation

    rng = np.random.default_rng(0)
    x = rng.normal(size=300)
    y = np.round(x + rng.normal(size=300), 0)           # many ties
    np.testing.assert_allclose(float(rank_correlation(jnp.asarray(x), jnp.asarray(y))),
                               stats.spearmanr(x, y).statistic, rtol=1e-4)
    assert np.isnan(float(rank_correlation(jnp.zeros(10), jnp.arange(10.0))))


def test_mega_does_not_propose_a_taken_goal_again_before_its_next_refit():
    """An env that took its lowest-density candidate is proposed its next-lowest one (on_reach=next
    can take several goals between two refits); the other envs' proposals stay."""
    pts, _ = _cluster_and_outliers()
    strat, state, ctx = _mega(pts, num_envs=4, mega_candidates=64)
    state = jax.jit(strat.refresh)(state, ctx, jax.random.PRNGKey(1), 0)
    first = np.asarray(strat.propose(state, jax.random.PRNGKey(0), 4))
    after = strat.taken(state, jnp.array([True, False, False, False]))
    second = np.asarray(strat.propose(after, jax.random.PRNGKey(0), 4))
    order = np.argsort(np.asarray(state.scores[0]))
    assert np.array_equal(second[0], np.asarray(state.goals[0, order[1]]))
    assert np.array_equal(second[1:], first[1:])


def test_ucgr_subset_default_is_per_family_and_at_most_the_batch():
    from ucgr.config import Config, resolve, validate
    from ucgr.errors import ConfigError

    assert resolve(validate(Config(env="pointmaze-u", method="ucgr")), False).ucgr_subset == 16
    assert resolve(validate(Config(env="navix-doorkey", method="ucgr")), True).ucgr_subset == 64
    small = validate(Config(env="navix-doorkey", method="ucgr", batch_size=32))
    assert resolve(small, True).ucgr_subset == 32          # the whole batch where it is smaller
    with pytest.raises(ConfigError, match="larger than the candidate batch"):
        validate(Config(env="navix-doorkey", method="ucgr", batch_size=32, ucgr_subset=64))


def test_achieved_commands_buffer_goals_uniformly():
    """The control: every proposal is an achieved goal of the buffer, each about equally often
    (no score: a rare outlier is no likelier than a goal of the dense cluster), and a fresh draw
    every round."""
    from ucgr import envs
    from ucgr.config import Config
    from ucgr.crl.learner import Learner
    from ucgr.goals import RefreshContext, achieved

    pts = jnp.asarray(np.arange(8, dtype=np.float32)[:, None].repeat(2, 1))
    buf = replay.init(len(pts), 1, 4, 2, 2, False)
    buf = buf._replace(next_goal=pts[:, None, :], count=jnp.asarray(len(pts), jnp.int32))
    cfg = Config(method="achieved", num_envs=4000, batch_size=64)
    task = envs.make("pointmaze-u")
    learner = Learner(cfg, task)
    strat = achieved.make(cfg, task, learner)
    state = strat.warm(strat.init(jax.random.PRNGKey(0), jnp.zeros((4, 2))), buf, None, jax.random.PRNGKey(1))
    ctx = RefreshContext(learner.init(jax.random.PRNGKey(0)), buf, None, None)
    counts = np.zeros(8)
    for r in range(20):
        state = strat.refresh(state, ctx, jax.random.PRNGKey(10 + r), r)
        g = np.asarray(strat.propose(state, jax.random.PRNGKey(100 + r), 4000))
        assert np.all(g[:, 0] == g[:, 1]) and set(np.unique(g[:, 0])) <= set(range(8))
        counts += np.bincount(g[:, 0].astype(int), minlength=8)
    np.testing.assert_allclose(counts / counts.sum(), 1 / 8, atol=0.02)


def test_ucgr_final_candidates_are_episode_ends_scored_by_their_pairs_and_one_goal_for_all():
    """``ucgr_candidates=final`` (JaxGCRL's UCGRGoalProposal): 100 pairs from the buffer, each
    one's episode's last achieved goal a candidate, scored by MinLSE over those pairs; every env
    commands the one argmin."""
    from ucgr import envs
    from ucgr.config import Config
    from ucgr.crl.learner import Learner
    from ucgr.goals import RefreshContext, minlse

    E, T, L = 4, 40, 10          # 4 envs, 40 steps, episodes of 10 steps
    obs = jax.random.uniform(jax.random.PRNGKey(0), (T, E, 4), minval=0.0, maxval=3.0)
    goal = obs[..., :2]
    eid = jnp.broadcast_to((jnp.arange(T) // L)[:, None], (T, E)).astype(jnp.int32)
    buf = replay.insert(replay.init(T, E, 4, 2, 2, False), obs, jnp.zeros((T, E, 2)), goal, eid)
    cfg = Config(method="ucgr", ucgr_candidates="final", num_envs=8, batch_size=32, hidden=16, repr_dim=8)
    task = envs.make("pointmaze-u")
    learner = Learner(cfg, task)
    strat = minlse.make(cfg, task, learner)
    ls = learner.init(jax.random.PRNGKey(1))
    state = strat.init(jax.random.PRNGKey(0), jnp.zeros((4, 2)))
    state = jax.jit(strat.refresh)(state, RefreshContext(ls, buf, None, None), jax.random.PRNGKey(2), 0)
    cand = np.asarray(state.goals)
    assert cand.shape == (minlse.FINAL_PAIRS, 2)
    ends = np.asarray(goal[L - 1::L]).reshape(-1, 2)          # every episode's last achieved goal
    assert all(np.isclose(ends, g).all(1).any() for g in cand)
    g_repr = learner.encode_g(ls.critic, jnp.asarray(cand))
    np.testing.assert_allclose(np.asarray(state.scores),
                               np.asarray(minlse.minlse_scores(state.sa_repr, g_repr, cfg.energy)), rtol=1e-5)
    chosen = np.asarray(strat.propose(state, jax.random.PRNGKey(3), 8))
    assert (chosen == cand[np.argmin(np.asarray(state.scores))]).all()

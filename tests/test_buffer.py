"""Future-goal sampling: frequencies follow gamma^(t'-t), episode and env boundaries hold, FIFO."""

import jax
import jax.numpy as jnp
import numpy as np

from ucgr.crl import buffer as replay


def _filled(ep_len_pattern, num_envs=2, cap=64, unroll=8):
    """A buffer where next_goal = (env, global step index) so a sampled goal tells where it came from."""
    buf = replay.init(cap, num_envs, 2, 2, 1, False)
    t = 0
    ep = np.zeros(num_envs, np.int32)
    step_in_ep = np.zeros(num_envs, np.int32)
    total = cap
    for _ in range(total // unroll):
        obs = np.zeros((unroll, num_envs, 2), np.float32)
        ng = np.zeros((unroll, num_envs, 2), np.float32)
        eid = np.zeros((unroll, num_envs), np.int32)
        for u in range(unroll):
            for e in range(num_envs):
                obs[u, e] = (e, t)
                ng[u, e] = (e, t + 1)        # goal(s_{t+1})
                eid[u, e] = ep[e]
                step_in_ep[e] += 1
                if step_in_ep[e] >= ep_len_pattern[e]:
                    step_in_ep[e] = 0
                    ep[e] += 1
            t += 1
        buf = replay.insert(buf, jnp.asarray(obs), jnp.zeros((unroll, num_envs, 1)), jnp.asarray(ng), jnp.asarray(eid))
    return buf


def test_truncated_geometric_frequencies():
    gamma, n = 0.8, 6
    k = replay.truncated_geometric(jax.random.PRNGKey(0), gamma, jnp.full((200_000,), n))
    freq = np.bincount(np.asarray(k), minlength=n + 1)[1:] / k.shape[0]
    expected = gamma ** np.arange(n)
    expected /= expected.sum()
    np.testing.assert_allclose(freq, expected, atol=4e-3)
    assert int(k.min()) >= 1 and int(k.max()) <= n


def test_future_goal_frequencies_and_boundaries():
    gamma = 0.7
    ep_len = (10, 7)            # env 0: episodes of 10 steps, env 1: 7 steps
    buf = _filled(ep_len)
    batch = replay.sample(buf, jax.random.PRNGKey(1), 200_000, gamma)
    obs, goal = np.asarray(batch.obs), np.asarray(batch.goal)
    env, t = obs[:, 0].astype(int), obs[:, 1].astype(int)
    genv, gt = goal[:, 0].astype(int), goal[:, 1].astype(int)
    assert np.all(genv == env), "a goal crossed parallel environments"
    off = gt - t
    assert off.min() >= 1, "goal not strictly in the future"
    for e in (0, 1):
        L = ep_len[e]
        # never across an episode boundary: t and t'-1 lie in the same episode
        assert np.all((t[env == e] // L) == ((gt[env == e] - 1) // L))
        # frequencies for transitions at step 2 of a complete episode: P(k) ~ gamma^(k-1), k=1..L-2
        sel = (env == e) & (t % L == 2) & (t // L >= 1) & (t // L <= 4)
        n = L - 2
        freq = np.bincount(off[sel], minlength=n + 1)[1:n + 1] / sel.sum()
        expected = gamma ** np.arange(n)
        expected /= expected.sum()
        np.testing.assert_allclose(freq, expected, atol=0.02)


def test_last_step_of_episode_gets_its_final_state():
    buf = _filled((10, 7))
    batch = replay.sample(buf, jax.random.PRNGKey(2), 50_000, 0.9)
    obs, goal = np.asarray(batch.obs), np.asarray(batch.goal)
    last = (obs[:, 0] == 0) & (obs[:, 1] % 10 == 9)
    assert last.any()
    np.testing.assert_array_equal(goal[last, 1], obs[last, 1] + 1)


def test_fifo_overwrites_oldest():
    buf = replay.init(16, 1, 1, 1, 1, False)
    for r in range(5):  # 5 rounds of 8 into 16 slots: only rounds 3 and 4 remain
        x = jnp.full((8, 1, 1), float(r))
        buf = replay.insert(buf, x, jnp.zeros((8, 1, 1)), x, jnp.full((8, 1), r, jnp.int32))
    assert int(buf.count) == 16
    assert set(np.unique(np.asarray(buf.obs))) == {3.0, 4.0}
    g = replay.sample_goals(buf, jax.random.PRNGKey(0), 1000)
    assert set(np.unique(np.asarray(g))) == {3.0, 4.0}


def test_navix_buffer_stores_uint8_and_trains_as_float32():
    """Navix grids go into the buffer as uint8 (a quarter of the memory) and come back as the very
    float32 the task made: the same rounds of acting fill both buffers alike, their batches are equal
    bit for bit, and the critic's and actor's gradients from them agree to float rounding (XLA fuses
    the two input types differently, so the last bits may differ; Adam's first steps would then
    magnify them, which is why trained parameters are not compared)."""
    import dataclasses

    from ucgr.config import Config
    from ucgr.training.trainer import make_train

    cfg = Config(env="navix-empty-5x5", goal="full", method="ucgr", num_envs=8, unroll_length=4,
                 updates_per_round=2, batch_size=16, hidden=16, layers=1, repr_dim=8, prefill_steps=64,
                 buffer_size=512, num_evals=1, eval_episodes=2, steps=64 + 8 * 32)
    results, trainers = {}, {}
    for compact in (True, False):
        tr = make_train(cfg)
        if not compact:
            tr.task = dataclasses.replace(tr.task, obs_levels=None, goal_levels=None)
        results[compact] = jax.jit(lambda k: tr.run_rounds(tr.init(k), 0, 4, False))(jax.random.PRNGKey(0))
        trainers[compact] = tr
    assert results[True].carry.buffer.obs.dtype == jnp.uint8 and results[True].carry.buffer.next_goal.dtype == jnp.uint8
    assert results[False].carry.buffer.obs.dtype == jnp.float32
    batch = replay.sample(results[True].carry.buffer, jax.random.PRNGKey(1), 32, 0.9)
    ref = replay.sample(results[False].carry.buffer, jax.random.PRNGKey(1), 32, 0.9)
    np.testing.assert_array_equal(np.asarray(batch.obs), np.asarray(ref.obs))
    np.testing.assert_array_equal(np.asarray(batch.goal), np.asarray(ref.goal))
    grads = {}
    for compact, b in ((True, batch), (False, ref)):
        lrn, ls = trainers[compact].learner, results[compact].carry.learner
        c_grad, aux = jax.jit(jax.grad(lrn.critic_loss, has_aux=True))(ls.critic, b)
        shared = lrn.shared_forward(aux)
        a_grad = jax.jit(lambda a: jax.grad(lrn.actor_loss, has_aux=True)(a, ls.critic, ls.log_alpha, b,
                                                                           jax.random.PRNGKey(2), shared)[0])(ls.actor)
        grads[compact] = (c_grad, a_grad)
    for a, b in zip(jax.tree.leaves(grads[True]), jax.tree.leaves(grads[False])):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-5, atol=1e-7)


def test_final_pairs_carry_the_last_goal_of_their_own_episode():
    """JaxGCRL's UCGR candidates (``ucgr_candidates=final``): each sampled pair's goal is the last
    stored achieved goal of the pair's own episode in its own env, never a later episode's."""
    lens = [5, 7]
    buf = _filled(lens)
    b = replay.sample_final(buf, jax.random.PRNGKey(0), 512)
    env, t = np.asarray(b.obs[:, 0]).astype(int), np.asarray(b.obs[:, 1]).astype(int)
    g_env, g_t = np.asarray(b.goal[:, 0]).astype(int), np.asarray(b.goal[:, 1]).astype(int)
    assert (g_env == env).all()
    last = np.array([(t_ // lens[e] + 1) * lens[e] for e, t_ in zip(env, t)])   # goal(s_t') of its last step t'
    stored = int(buf.count)
    assert (g_t == np.minimum(last, stored)).all()
    assert len(np.unique(g_t)) > 5     # many episodes' ends, not one

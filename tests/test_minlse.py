"""What MinLSE's score sees at the critic's optimum (docs/minlse.md), checked exactly on a chain.

A 10-state chain (left / right, clipped at the ends), a uniform random behaviour policy, episodes
of 30 steps from state 0, gamma 0.9. The optimal forward-InfoNCE critic is
f*(s, a, g) = log p(g | s, a) / p(g) (c(s, a) = 0, as the logsumexp regulariser makes it); it is
scored with the library's own ``minlse_scores`` through a dot-product energy whose state-action
codes are one-hot and whose goal codes are the columns of f*.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ucgr.training.diagnostics import rank_correlation
from ucgr.goals.minlse import minlse_scores

N, GAMMA, T, K = 10, 0.9, 30, 256


def _chain():
    P = np.zeros((N, 2, N))
    for s in range(N):
        P[s, 0, max(s - 1, 0)] = 1.0
        P[s, 1, min(s + 1, N - 1)] = 1.0
    p_pi = P.mean(1)
    # a goal is the state k >= 1 steps later with probability (1 - gamma) gamma^(k-1)
    occupancy = (1 - GAMMA) * np.linalg.inv(np.eye(N) - GAMMA * p_pi)
    p_g_sa = np.einsum("sat,tg->sag", P, occupancy)
    d, visits = np.eye(N)[0], np.zeros(N)
    for _ in range(T):
        visits, d = visits + d, d @ p_pi
    rho = np.repeat(visits[:, None] / visits.sum(), 2, 1) / 2      # the buffer's (s, a)
    p_g = np.einsum("sa,sag->g", rho, p_g_sa)
    return rho, p_g_sa, p_g, np.log(p_g_sa) - np.log(p_g)


def _scores(rows, f, goals=np.arange(N)):
    """MinLSE over the given (s, a) rows for each of ``goals``, through the library's scoring."""
    sa = jnp.asarray(np.eye(2 * N)[rows], jnp.float32)                    # one-hot (s, a) codes
    g = jnp.asarray(f.reshape(2 * N, N)[:, goals].T, jnp.float32)         # psi(g) = f*(., ., g)
    return np.asarray(minlse_scores(sa, g, "dot"))


def test_column_logsumexp_is_flat_at_the_optimum():
    rho, p_g_sa, p_g, f = _chain()
    # over the buffer's rows, weighted as the buffer holds them: exactly log 1 for every goal
    exact = np.log(np.einsum("sa,sag->g", rho, np.exp(f)))
    np.testing.assert_allclose(exact, 0.0, atol=1e-9)
    # over critic batches of K triples (s, a, g+) with each positive's own row in its column, the
    # mean score per goal: flat to within 0.05 nats (sampling error only)
    rng = np.random.default_rng(0)
    total, count = np.zeros(N), np.zeros(N)
    cdf = np.cumsum(p_g_sa, -1)
    for _ in range(100):
        rows = rng.choice(2 * N, K, p=rho.ravel())
        s, a = np.unravel_index(rows, rho.shape)
        goals = np.minimum((rng.random(K)[:, None] > cdf[s, a]).sum(-1), N - 1)
        col = _scores(rows, f, goals)
        np.add.at(total, goals, col)
        np.add.at(count, goals, 1)
    assert count.min() > 1000
    mean = total / count - np.log(K)
    assert mean.max() - mean.min() < 0.05, mean


def test_start_rows_track_distance_from_the_start():
    rho, p_g_sa, p_g, f = _chain()
    start_rows = np.array([0, 1])          # state 0 with both actions
    s = _scores(start_rows, f)
    np.testing.assert_allclose(s, np.log(np.exp(f[0]).sum(0)), rtol=1e-5, atol=1e-5)
    # log p(g | start) / p(g) (+ log 2): falls with every step away from the start, by over a nat in all
    assert np.all(np.diff(s) < 0)
    assert s[0] - s[-1] > 1.0
    dist = jnp.arange(N, dtype=jnp.float32)
    assert float(rank_correlation(jnp.asarray(s), dist)) == -1.0


def test_masked_rank_correlation_ignores_the_masked_entries():
    x = jnp.asarray([1.0, 2.0, 3.0, 4.0, 100.0])
    y = jnp.asarray([1.0, 2.0, 3.0, 4.0, -5.0])
    assert float(rank_correlation(x, y)) < 0.5
    assert float(rank_correlation(x, y, jnp.asarray([True] * 4 + [False]))) == 1.0


# Slow (about 27 s on two cores: ucgr compiled on a Navix task).
@pytest.mark.slow
def test_ucgr_rows_start_trains_and_draws_its_rows_from_training_layouts(tmp_path, monkeypatch):
    """``ucgr train --ucgr-rows start`` on DoorKey-5x5's drawn layouts trains to its rows, and every
    start state MinLSE scores with comes from a training reset key (``Task.train_reset``: the low bit
    of its last word cleared), never an evaluation one; the start rows are drawn at every refresh."""
    import json

    from ucgr import cli, envs
    from ucgr.goals import minlse

    seen, phase = {"start_rows": [], "other": []}, ["other"]
    real_from_config, real_start_rows = envs.from_config, minlse.start_rows

    def from_config(cfg):
        task = real_from_config(cfg)
        real_reset = task.reset

        def reset(key):
            tag = phase[0]   # where the reset was traced
            jax.debug.callback(lambda k: seen[tag].append(np.asarray(k).reshape(-1, 2)), key)
            return real_reset(key)

        import dataclasses
        return dataclasses.replace(task, reset=reset)

    def start_rows(*a, **k):
        phase[0] = "start_rows"
        try:
            return real_start_rows(*a, **k)
        finally:
            phase[0] = "other"

    monkeypatch.setattr(envs, "from_config", from_config)
    monkeypatch.setattr(minlse, "start_rows", start_rows)
    d = tmp_path / "run"
    flags = {"env": "navix-doorkey-5x5", "method": "ucgr", "ucgr-rows": "start", "num-envs": 8, "unroll-length": 8,
             "updates-per-round": 1, "batch-size": 16, "hidden": 16, "layers": 1, "repr-dim": 8, "ucgr-subset": 4,
             "prefill-steps": 64, "buffer-size": 1024, "num-evals": 2, "eval-episodes": 8, "steps": 64 + 2 * 64,
             "run-dir": d}
    cli.main(["train", "--quiet", *[a for k, v in flags.items() for a in (f"--{k}", str(v))]])
    jax.effects_barrier()
    rows = [json.loads(line) for line in (d / "metrics.jsonl").read_text().splitlines()]
    assert [r["eval"] for r in rows] == [1, 2] and (d / "summary.json").is_file()
    assert json.loads((d / "config.json").read_text())["ucgr_rows"] == "start"
    assert all(np.isfinite(v) for r in rows for k, v in r.items() if k.startswith("loss/")), rows
    starts = np.concatenate(seen["start_rows"])
    assert len(starts) >= 2, len(starts)                       # drawn at the refreshes of the run
    assert (starts[:, 1] % 2 == 0).all(), starts               # training layouts only
    other = np.concatenate(seen["other"])
    assert (other[:, 1] % 2 == 1).any()                         # (the evaluation's resets were seen too)

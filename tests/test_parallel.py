"""Sharding over devices: a 2-device run computes the same metrics as a 1-device run.

Runs in a subprocess because the CPU's device count must be set before JAX starts.
"""

import json
import os
import subprocess
import sys
import textwrap

import jax
import numpy as np

from ucgr.crl import buffer as replay

SCRIPT = textwrap.dedent("""
    import json, sys
    import jax
    from ucgr.config import Config
    from ucgr.training.driver import run
    from ucgr.training.placement import placement
    from ucgr.training.trainer import make_train
    base = Config(env="pointmaze-u", method="ucgr", num_envs=16, unroll_length=8, updates_per_round=2,
                  batch_size=32, hidden=32, layers=2, repr_dim=16, prefill_steps=256, buffer_size=4096,
                  num_evals=2, eval_episodes=8, steps=256 + 2 * 2 * 128, ucgr_subset=4)
    cfg2 = base.replace(devices=2)
    tr = make_train(cfg2)
    state = placement(cfg2)[1](tr.compiled().fresh(jax.random.split(jax.random.PRNGKey(0), 1)))
    shards = len(state.carry.buffer.obs.sharding.device_set)
    rows = {n: run(base.replace(devices=n), progress=False, run_dir=sys.argv[1] + f"/d{n}").rows for n in (1, 2)}
    print(json.dumps({"devices": jax.device_count(), "buffer_shards": shards, "rows": rows}))
""")

# Float32 sums in another order: a few updates of a small network stay within this.
TOLERANCE = 1e-4


def test_two_devices_match_one_device(tmp_path):
    env = {**os.environ, "XLA_FLAGS": "--xla_force_host_platform_device_count=2", "JAX_PLATFORMS": "cpu"}
    out = subprocess.run([sys.executable, "-c", SCRIPT, str(tmp_path)], env=env, capture_output=True, text=True,
                         timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    res = json.loads(out.stdout.strip().splitlines()[-1])
    assert res["devices"] == 2 and res["buffer_shards"] == 2
    one, two = res["rows"]["1"], res["rows"]["2"]
    assert len(one) == len(two) == 2
    for a, b in zip(one, two):
        for k in a:
            if k in ("wall_time", "steps_per_sec"):
                continue
            if np.isnan(a[k]) and np.isnan(b[k]):   # undefined in both (a rank correlation of constant scores)
                continue
            assert abs(a[k] - b[k]) <= TOLERANCE * (1 + abs(a[k])), (k, a[k], b[k])


def _old_way_offsets(key, gamma, length, t, n):
    """The Brax-based CRL code's construction: an L x L matrix of gamma^(t'-t) over t' > t, one row drawn."""
    idx = np.arange(length)
    probs = (idx[None, :] > idx[:, None]) * gamma ** (idx[None, :] - idx[:, None]).astype(np.float32)
    logits = jax.numpy.log(jax.numpy.asarray(probs[t]))
    return np.asarray(jax.random.categorical(key, logits, shape=(n,))) - t


def test_truncated_geometric_matches_the_matrix_construction():
    gamma, length, n = 0.9, 25, 200_000
    for t in (0, 10, 22):
        old = _old_way_offsets(jax.random.PRNGKey(t), gamma, length, t, n)
        new = np.asarray(replay.truncated_geometric(jax.random.PRNGKey(100 + t), gamma,
                                                    jax.numpy.full((n,), length - 1 - t)))
        m = length - 1 - t
        f_old = np.bincount(old, minlength=m + 1)[1:m + 1] / n
        f_new = np.bincount(new, minlength=m + 1)[1:m + 1] / n
        np.testing.assert_allclose(f_new, f_old, atol=5e-3)

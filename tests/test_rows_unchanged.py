"""The metrics rows a run writes are a function of its configuration and seed only: the same config
and seed give the rows recorded in ``tests/data/rows.json`` (every metric of every evaluation), on a
point maze and on a task whose layouts are drawn per episode. A change that moves code around the
loop (the monitor, the carry, the strategies) must leave them as they are; a change that means to
alter the numbers records them again with ``UCGR_WRITE_ROWS=1 pytest tests/test_rows_unchanged.py``
and says why in its commit."""

import json
import os
from pathlib import Path

import jax
import numpy as np
import pytest

from ucgr.config import Config
from ucgr.training.trainer import make_train

DATA = Path(__file__).parent / "data" / "rows.json"
TINY = dict(num_envs=16, unroll_length=8, updates_per_round=2, batch_size=32, hidden=32, layers=2, repr_dim=16,
            buffer_size=4096, num_evals=2, eval_episodes=8, mega_kde_samples=64, mega_candidates=8, ucgr_subset=4)
CASES = {
    "pointmaze-u/ucgr": Config(env="pointmaze-u", method="ucgr", prefill_steps=256, steps=256 + 2 * 2 * 128, **TINY),
    "pointmaze-u/mega": Config(env="pointmaze-u", method="mega", prefill_steps=256, steps=256 + 2 * 2 * 128, **TINY),
    # recorded with the one-hot input, the drawn-layout default then
    "navix-doorkey/ucgr": Config(env="navix-doorkey", method="ucgr", prefill_steps=128, steps=128 + 2 * 2 * 128,
                                 episode_length=12, navix_obs="onehot", **TINY),
    "navix-doorkey/crl": Config(env="navix-doorkey", method="crl", prefill_steps=128, steps=128 + 2 * 2 * 128,
                                episode_length=12, navix_obs="onehot", **TINY),
}


def _rows(cfg):
    _, metrics = make_train(cfg).train_seeds(jax.random.split(jax.random.PRNGKey(3), 2))
    return {k: np.asarray(v, np.float64).tolist() for k, v in sorted(jax.device_get(metrics).items())}


@pytest.mark.parametrize("name", sorted(CASES))
def test_the_same_config_and_seed_give_the_recorded_rows(name):
    rows = _rows(CASES[name])
    if os.environ.get("UCGR_WRITE_ROWS"):
        data = json.loads(DATA.read_text()) if DATA.exists() else {}
        data[name] = rows
        DATA.write_text(json.dumps(data, indent=0, sort_keys=True) + "\n")
        pytest.skip("recorded")
    want = json.loads(DATA.read_text())[name]
    assert sorted(rows) == sorted(want), set(rows) ^ set(want)
    for k in want:
        np.testing.assert_allclose(np.asarray(rows[k], float), np.asarray(want[k], float), rtol=1e-4, atol=1e-5,
                                   err_msg=k)

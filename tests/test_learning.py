"""Learning outcomes within a step budget (not timings).

The CI check trains `crl` on pointmaze-u for 1M environment steps (about a minute here) and asserts
that at least half of the easy goals are reached; the slow check is the README's documented budget.
"""

import pytest

from ucgr.config import Config
from ucgr.runner import run


def test_crl_learns_pointmaze_u_in_ci_budget(tmp_path):
    cfg = Config(env="pointmaze-u", method="crl", steps=1_000_000, num_evals=4, seed=0)
    res = run(cfg, progress=False, run_dir=tmp_path)
    assert res.last("easy/success") >= 0.5, res.rows[-1]


@pytest.mark.slow
def test_documented_budget_pointmaze_u(tmp_path):
    cfg = Config(env="pointmaze-u", method="crl", steps=4_000_000, seed=0)
    res = run(cfg, progress=False, run_dir=tmp_path)
    assert res.last("easy/success") >= 0.8, res.rows[-1]

import os

# Tests run on the CPU, in float32, deterministically; keep XLA from grabbing every core's threads twice.
os.environ.setdefault("JAX_PLATFORMS", "cpu")

import pytest  # noqa: E402

from ucgr.config import Config  # noqa: E402


@pytest.fixture
def tiny_cfg():
    """A configuration small enough to compile and train a few rounds in seconds."""
    return Config(env="pointmaze-u", method="crl", num_envs=16, unroll_length=8, updates_per_round=2,
                  batch_size=32, hidden=32, layers=2, repr_dim=16, prefill_steps=256, buffer_size=4096,
                  num_evals=2, eval_episodes=8, steps=256 + 2 * 2 * 128, mega_kde_samples=64, mega_pool=64,
                  mega_candidates=8, ucgr_subset=4)

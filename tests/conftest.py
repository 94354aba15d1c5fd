import os

# Tests run on the CPU, in float32, deterministically; keep XLA from grabbing every core's threads twice.
os.environ.setdefault("JAX_PLATFORMS", "cpu")
# Most tests check mechanics (shapes, resume, vmapped = sequential), where compiling is the whole
# cost: XLA's optimisations are off for them, and for the `ucgr` subprocesses they start (the
# variable is inherited). Tests that measure learning are marked `optimized`.
os.environ.setdefault("JAX_DISABLE_MOST_OPTIMIZATIONS", "1")
# One fresh compilation cache per test session (ucgr.cache): tests that compile the same tiny
# program again, in this process or in a `ucgr train` subprocess, load it instead. Fresh each
# session, so a run still starts from nothing.
if "UCGR_CACHE_DIR" not in os.environ and "JAX_COMPILATION_CACHE_DIR" not in os.environ:
    import tempfile

    os.environ["UCGR_CACHE_DIR"] = tempfile.mkdtemp(prefix="ucgr-test-xla-")

from ucgr.cache import enable_compilation_cache  # noqa: E402

enable_compilation_cache()

import pytest  # noqa: E402

from ucgr.config import Config  # noqa: E402


@pytest.fixture(autouse=True)
def _xla_optimisations(request):
    """XLA's optimisations on for tests marked `optimized` (as a user's run would compile)."""
    if request.node.get_closest_marker("optimized") is None:
        yield
        return
    import jax

    old = jax.config.read("jax_disable_most_optimizations")
    jax.config.update("jax_disable_most_optimizations", False)
    try:
        yield
    finally:
        jax.config.update("jax_disable_most_optimizations", old)


@pytest.fixture
def tiny_cfg():
    """A configuration small enough to compile and train a few rounds in seconds."""
    return Config(env="pointmaze-u", method="crl", num_envs=16, unroll_length=8, updates_per_round=2,
                  batch_size=32, hidden=32, layers=2, repr_dim=16, prefill_steps=256, buffer_size=4096,
                  num_evals=2, eval_episodes=8, steps=256 + 2 * 2 * 128, mega_kde_samples=64, mega_pool=64,
                  mega_candidates=8, ucgr_subset=4)

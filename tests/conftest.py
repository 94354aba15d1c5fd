import os

# The environment as the session found it: the learning checks train in a process started with it.
USER_ENVIRON = dict(os.environ)
# Tests run on the CPU, in float32, deterministically; keep XLA from grabbing every core's threads twice.
os.environ.setdefault("JAX_PLATFORMS", "cpu")
# Most tests check mechanics (shapes, resume, vmapped = sequential), where compiling is the whole
# cost: they compile quickly (XLA's optimisations and its newer CPU emitters off, ucgr.training.cache), and
# so do the `ucgr` subprocesses they start (the variables are inherited). Set before JAX is
# imported: it reads the first when imported, XLA the flags when its CPU backend starts.
os.environ.setdefault("JAX_DISABLE_MOST_OPTIMIZATIONS", "1")
# One fresh compilation cache per test session (ucgr.training.cache): tests that compile the same tiny
# program again, in this process or in a `ucgr train` subprocess, load it instead. Fresh each
# session, so a run still starts from nothing.
if "UCGR_CACHE_DIR" not in os.environ and "JAX_COMPILATION_CACHE_DIR" not in os.environ:
    import tempfile

    os.environ["UCGR_CACHE_DIR"] = tempfile.mkdtemp(prefix="ucgr-test-xla-")

from ucgr.training.cache import enable_compilation_cache, fast_compile_vars  # noqa: E402

os.environ.update(fast_compile_vars())
enable_compilation_cache()

import signal  # noqa: E402

import pytest  # noqa: E402

from ucgr.config import Config  # noqa: E402


@pytest.fixture
def user_environ():
    """The environment of a user's run: this session's, without its quick-compile variables."""
    env = dict(os.environ)
    for k in fast_compile_vars({}):
        env.pop(k, None)
        if k in USER_ENVIRON:
            env[k] = USER_ENVIRON[k]
    return env


@pytest.fixture
def tiny_cfg():
    """A configuration small enough to compile and train a few rounds in seconds."""
    return Config(env="pointmaze-u", method="crl", num_envs=16, unroll_length=8, updates_per_round=2,
                  batch_size=32, hidden=32, layers=2, repr_dim=16, prefill_steps=256, buffer_size=4096,
                  num_evals=2, eval_episodes=8, steps=256 + 2 * 2 * 128, mega_kde_samples=64,
                  mega_candidates=8, ucgr_subset=4)


@pytest.fixture(autouse=True)
def _sigint_as_at_a_terminal():
    """SIGINT handled as at a terminal (KeyboardInterrupt), also where the suite was started as a
    background job, which inherits SIGINT ignored: the interrupt tests need the run to see it."""
    old = signal.getsignal(signal.SIGINT)
    if old == signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, old)


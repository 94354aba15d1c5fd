"""Compiling on a CPU: a persistent XLA compilation cache, and quick-compile settings for short runs.

On a CPU, compiling the training loop is a large part of a short run's wait. JAX can keep compiled
programs on disk, so running the same task and settings again (a resumed run, a repeated sweep
cell, the next seed of the same setting in another process) skips compilation. The command line
turns it on; the library leaves JAX's configuration alone unless asked.

``UCGR_CACHE_DIR`` picks the folder (default ``$XDG_CACHE_HOME/ucgr/xla``, i.e.
``~/.cache/ucgr/xla``); ``UCGR_CACHE_DIR=off`` turns it off. A ``JAX_COMPILATION_CACHE_DIR`` the
user has set wins over both.

:func:`fast_compile_vars` are the environment variables of a quick compile (smoke cells, the
mechanics tests), for processes that have not started JAX yet.
"""

from __future__ import annotations

import os
from pathlib import Path


def cache_dir() -> Path | None:
    """The folder the command line caches compiled programs in, or None when turned off."""
    if os.environ.get("JAX_COMPILATION_CACHE_DIR"):
        return Path(os.environ["JAX_COMPILATION_CACHE_DIR"])
    value = os.environ.get("UCGR_CACHE_DIR", "")
    if value.lower() in ("off", "0", "none", "false"):
        return None
    if value:
        return Path(value)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "ucgr" / "xla"


def enable_compilation_cache() -> Path | None:
    """Point JAX's persistent compilation cache at :func:`cache_dir`; returns the folder used."""
    path = cache_dir()
    if path is None:
        return None
    import jax

    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError:
        return None  # a read-only home: run without the cache rather than fail
    jax.config.update("jax_compilation_cache_dir", str(path))
    # Only programs that took a while to compile are worth a file (the training loop, evaluation).
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
    return path


# XLA's CPU fusion emitters (its newer, MLIR-based code generator) compile about twice as slowly as
# the older emitters, but the programs they make train faster (docs/decisions.md, "Quick compiles"),
# so only quick compiles turn them off.
FAST_COMPILE_XLA_FLAGS = ("--xla_cpu_use_fusion_emitters=false",)


def fast_compile_vars(environ=None) -> dict[str, str]:
    """The variables that make XLA compile quickly: most optimisations off, the older CPU emitters.

    Returns the two variables, their values merged with ``environ``'s (default ``os.environ``,
    which is not changed): a flag or variable already set there is kept. XLA reads its flags once,
    when JAX starts its CPU backend, so they take effect in a process started with them (a sweep's
    workers, a test's subprocess) or one that has not yet run JAX.
    """
    environ = os.environ if environ is None else environ
    flags = environ.get("XLA_FLAGS", "").split()
    given = {f.split("=")[0] for f in flags}
    flags += [f for f in FAST_COMPILE_XLA_FLAGS if f.split("=")[0] not in given]
    return {"JAX_DISABLE_MOST_OPTIMIZATIONS": environ.get("JAX_DISABLE_MOST_OPTIMIZATIONS", "1"),
            "XLA_FLAGS": " ".join(flags)}

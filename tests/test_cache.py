"""Compilation: the command line's persistent cache (where it lives, how to turn it off), and the
quick-compile variables."""

from pathlib import Path

from ucgr.training.cache import cache_dir


def test_cache_dir_rules(monkeypatch, tmp_path):
    monkeypatch.delenv("JAX_COMPILATION_CACHE_DIR", raising=False)
    monkeypatch.setenv("UCGR_CACHE_DIR", "off")
    assert cache_dir() is None
    monkeypatch.setenv("UCGR_CACHE_DIR", str(tmp_path / "c"))
    assert cache_dir() == tmp_path / "c"
    monkeypatch.delenv("UCGR_CACHE_DIR")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert cache_dir() == tmp_path / "ucgr" / "xla"
    monkeypatch.setenv("JAX_COMPILATION_CACHE_DIR", str(tmp_path / "j"))
    assert cache_dir() == Path(tmp_path / "j")


def test_fast_compile_vars_add_the_flags_and_keep_the_users():
    from ucgr.training.cache import FAST_COMPILE_XLA_FLAGS, fast_compile_vars

    env = {"XLA_FLAGS": "--xla_force_host_platform_device_count=2"}
    got = fast_compile_vars(env)
    assert got["JAX_DISABLE_MOST_OPTIMIZATIONS"] == "1"
    assert got["XLA_FLAGS"].split() == ["--xla_force_host_platform_device_count=2", *FAST_COMPILE_XLA_FLAGS]
    assert env == {"XLA_FLAGS": "--xla_force_host_platform_device_count=2"}  # not changed
    # a flag the user set, to either value, wins
    mine = {"XLA_FLAGS": "--xla_cpu_use_fusion_emitters=true", "JAX_DISABLE_MOST_OPTIMIZATIONS": "0"}
    assert fast_compile_vars(mine) == mine


def test_sweep_environ_sets_then_restores(monkeypatch):
    import os

    from ucgr.sweep.launch.cell import environ as _environ

    monkeypatch.setenv("UCGR_TEST_A", "before")
    monkeypatch.delenv("UCGR_TEST_B", raising=False)
    with _environ({"UCGR_TEST_A": "x", "UCGR_TEST_B": "y"}):
        assert (os.environ["UCGR_TEST_A"], os.environ["UCGR_TEST_B"]) == ("x", "y")
    assert os.environ["UCGR_TEST_A"] == "before" and "UCGR_TEST_B" not in os.environ

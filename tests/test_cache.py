"""The command line's persistent compilation cache: where it lives and how to turn it off."""

from pathlib import Path

from ucgr.cache import cache_dir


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

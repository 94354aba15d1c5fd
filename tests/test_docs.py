"""The README documents every setting with its current default, and the quick start stays true."""

from pathlib import Path

from ucgr.config import settings_markdown

README = (Path(__file__).resolve().parents[1] / "README.md").read_text()


def test_every_setting_and_default_in_readme():
    for line in settings_markdown().splitlines()[2:]:
        assert line in README, f"README settings table is stale: {line}"


def test_ci_runs_the_readme_test_command():
    ci = (Path(__file__).resolve().parents[1] / ".ci" / "run").read_text()
    cmd = 'python3 -m venv .venv && .venv/bin/pip install -e ".[test]" && .venv/bin/python -m pytest'
    assert cmd in README and cmd in ci

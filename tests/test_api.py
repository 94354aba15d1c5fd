"""The API a researcher drives: ``ucgr.train(cfg, progress_fn=...)``, the library's lines on the
``ucgr`` logger (silenced like any other logger), and the command line's refusals."""

import logging
import subprocess
import sys
from pathlib import Path

import pytest

import ucgr
from ucgr import cli

SIZES = Path(__file__).resolve().parents[1] / "benchmarks" / "data" / "cell-sizes.txt"


@pytest.fixture
def silenced():
    lib = logging.getLogger("ucgr")
    level = lib.level
    lib.setLevel(logging.CRITICAL)
    yield
    lib.setLevel(level)


def test_a_silenced_logger_leaves_stdout_and_stderr_empty(tiny_cfg, tmp_path, capsys, silenced):
    result = ucgr.train(tiny_cfg.replace(run_dir=str(tmp_path / "run")))
    assert result.rows and (tmp_path / "run" / "summary.json").is_file()
    out, err = capsys.readouterr()
    assert out == "" and err == "", (out, err)


def test_the_librarys_lines_are_printed_where_logging_is_not_configured(capsys, monkeypatch):
    monkeypatch.setattr(logging.getLogger(), "handlers", [])   # pytest's own capture off the root logger
    logging.getLogger("ucgr.training.driver").info("a line")
    logging.getLogger("ucgr.sweep.plan").warning("a warning")
    logging.getLogger("ucgr.training.driver.progress").debug("no line", extra={"progress": {"event": "close"}})
    assert capsys.readouterr() == ("a line\n", "a warning\n")


def test_progress_fn_is_called_once_per_evaluation_with_steps_and_metrics(tiny_cfg, tmp_path, silenced):
    calls = []
    result = ucgr.train(tiny_cfg, progress_fn=lambda step, metrics: calls.append((step, metrics)),
                        run_dir=str(tmp_path / "run"))
    assert len(calls) == tiny_cfg.num_evals
    steps = [s for s, _ in calls]
    assert all(isinstance(s, int) for s in steps) and steps == sorted(set(steps)) and steps[0] > 0
    assert steps == [r["env_steps"] for r in result.rows]   # one seed: a row per evaluation
    for (_, metrics), row in zip(calls, result.rows):
        assert {"easy/success", "hard/success", "wall_time", "steps_per_sec"} <= set(metrics)
        assert all(isinstance(v, float) for v in metrics.values())
        assert metrics["easy/success"] == pytest.approx(row["easy/success"])


def test_the_library_configures_no_root_logger():
    code = "import logging, ucgr, ucgr.cli; print(len(logging.getLogger().handlers), logging.getLogger().level)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.split() == ["0", str(logging.WARNING)]


def _refused(capsys, argv) -> str:
    with pytest.raises(SystemExit) as e:
        cli.main(argv)
    err = capsys.readouterr().err
    assert e.value.code == 2 and len(err.strip().splitlines()) == 1, err
    return err


def test_train_distributed_is_refused(capsys):
    assert "No such option '--distributed'" in _refused(capsys, ["train", "--distributed"])


@pytest.mark.parametrize("argv", [["table", "--bogus"], ["table", "runs", "--bogus", "docs/figures"],
                                  ["table", "final", "--bogus"], ["table"]])
def test_a_bad_table_invocation_is_one_line_exit_2(capsys, argv):
    _refused(capsys, argv)


def test_each_table_mode_has_its_help_and_the_old_forms_still_work(capsys):
    for mode in ("runs", "final", "summary", "claims", "corr", "file", "update", "collect"):
        cli.main(["table", mode, "--help"])
        assert f"Usage: ucgr table {mode} [OPTIONS]" in capsys.readouterr().out
    cli.main(["table", "--file", str(SIZES)])
    old = capsys.readouterr().out
    cli.main(["table", "file", str(SIZES)])
    assert capsys.readouterr().out == old and old.startswith("| suite | cell |")

"""``ucgr sweep --dry-run`` sizes a cell from shapes alone: its training state is what the compiled
program holds between chunks (XLA's own memory analysis on this CPU), and ``--device-memory`` too
small for a cell refuses it before anything compiles."""

from __future__ import annotations

import pytest

from ucgr import cli

from ucgr.sweep import sizing
from ucgr.training import restore
from ucgr.sweep import plan as sw


@pytest.mark.parametrize("suite,env", [("pointmaze", "pointmaze-u"), ("navix", "navix-doorkey"),
                                       ("antmaze-substate", "antmaze-u")])
def test_the_dry_runs_state_is_what_the_compiled_program_holds(suite, env):
    c = sw.suite_cells(suite, "smoke", tasks=[env], methods=["ucgr"])[0][0]
    size = sizing.cell_size(c.cfg, c.seeds)
    trainer, like = restore.state_shapes(c.cfg, c.seeds)
    m = trainer.compiled().chunk.lower(like, 0, 1, True).compile().memory_analysis()
    # The carry goes in and comes out donated (aliased): what the program holds is one state.
    held = m.argument_size_in_bytes + m.output_size_in_bytes - m.alias_size_in_bytes
    print(f"{env}: state from shapes {size.state:,} B, held by the compiled chunk {held:,} B, "
          f"its temporaries {m.temp_size_in_bytes:,} B")
    assert abs(size.state - held) <= 0.25 * held
    # A short run's buffer holds only its own transitions: its checkpoints are at most the state.
    assert 0 < size.checkpoint <= size.state + 2 ** 16 and size.disk == size.checkpoint * (size.keep + 1)


def test_too_little_device_memory_refuses_the_cell_before_compiling(capsys, monkeypatch, tmp_path):
    import ucgr.training.driver

    monkeypatch.setattr(ucgr.training.driver, "run", lambda *a, **k: (_ for _ in ()).throw(AssertionError("compiled")))
    out = tmp_path / "sw"
    with pytest.raises(SystemExit) as e:
        cli.main(["sweep", "--suite", "pointmaze", "--scale", "smoke", "--env", "pointmaze-u", "--method", "ucgr",
                  "--device-memory", "0.0001", "--out", str(out), "--quiet"])
    err = capsys.readouterr().err
    assert e.value.code == 2 and "--device-memory is 0.0001 GiB" in err and len(err.strip().splitlines()) == 1, err
    assert not out.exists()


def test_the_dry_run_lists_each_cells_memory_and_disk(capsys):
    cli.main(["sweep", "--suite", "pointmaze", "--scale", "smoke", "--env", "pointmaze-u", "--method", "ucgr,crl",
              "--dry-run"])
    lines = capsys.readouterr().out.strip().splitlines()
    names = [c.name for c in sw.suite_cells("pointmaze", "smoke", tasks=["pointmaze-u"], methods=["ucgr", "crl"])[0]]
    assert len(lines) == len(names) + 1 and lines[-1].startswith(f"{len(names)} cells")
    for name, line in zip(names, lines):
        assert line.startswith(name) and " state " in line and "iB" in line and " checkpoints " in line

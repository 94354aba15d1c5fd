"""The task registry (ucgr.envs.registry) is the one place a task is declared: a task registered there is
listed by `ucgr envs`, validated, trained, swept and plotted with no other change; and the import
direction holds (nothing under ucgr.envs imports ucgr.config; ucgr.config loads no JAX)."""

import ast
import json
import subprocess
import sys
from pathlib import Path

import pytest

import ucgr
from ucgr import cli
from ucgr.envs import registry as tasks
from ucgr.envs.catalogue import point_maze_spec
from ucgr.config import validate
from ucgr.errors import ConfigError

SRC = Path(ucgr.__file__).parent

TINY_MAZE = """
#####
#R.G#
#.#G#
#GGG#
#####
"""


@pytest.fixture
def tiny_task():
    from ucgr.envs.layouts import Layout

    layout = Layout.from_text(TINY_MAZE, "tiny")
    spec = tasks.register(point_maze_spec("pointmaze-tiny", layout, "point mass in a tiny test maze"))
    try:
        yield spec
    finally:
        tasks.unregister("pointmaze-tiny")


def test_a_registered_task_is_listed_validated_trained_swept_and_plotted(tiny_task, tiny_cfg, tmp_path, capsys):
    from ucgr.report import plots
    from ucgr.report.cells import find_runs

    # `ucgr envs` lists it from its spec
    from ucgr.sweep import plan as sweep
    cli.main(["envs"])
    out = capsys.readouterr().out
    line = next(ln for ln in out.splitlines() if ln.startswith("pointmaze-tiny "))
    assert "point mass in a tiny test maze" in line and "eval: easy (5 goals)" in line
    assert f"episode {tiny_task.default_episode_length()} steps" in line
    # validation knows it, its goal spaces, and that its actions are continuous
    cfg = validate(tiny_cfg.replace(env="pointmaze-tiny", run_dir=str(tmp_path / "run")))
    with pytest.raises(ConfigError, match="finite action set"):
        validate(cfg.replace(sa_encoder="heads"))
    with pytest.raises(ConfigError, match="unknown task 'pointmaze-tinyy'.*did you mean 'pointmaze-tiny'"):
        validate(cfg.replace(env="pointmaze-tinyy"))
    # it trains through the Python API (its family's defaults apply)
    import ucgr

    res = ucgr.train(cfg)
    assert len(res.rows) == cfg.num_evals and {"easy/success", "hard/success"} <= set(res.rows[-1])
    saved = json.loads((tmp_path / "run" / "config.json").read_text())
    assert saved["env"] == "pointmaze-tiny" and saved["resolved"]["updates_per_round"] == 2
    assert (tmp_path / "run" / "curriculum" / "eval_002.png").is_file()
    # a sweep compares crl on the set it trains on, ucgr on both
    cells = sweep.expand(["pointmaze-tiny"], ["crl", "ucgr"], base={"steps": 200_000, "num_evals": 2})
    assert {c.name: c.eval_sets for c in cells} == {
        "pointmaze-tiny__substate__crl-easy": ("easy",), "pointmaze-tiny__substate__crl-hard": ("hard",),
        "pointmaze-tiny__substate__ucgr": ("easy", "hard")}
    # the figures read the run back and ask the spec for the distance unit
    (run,) = find_runs([tmp_path / "run"])
    assert run.env == "pointmaze-tiny" and run.eval_sets == ("easy",) and not run.same_sets
    assert plots._distance_unit("pointmaze-tiny") == "maze cells"
    fig, ps = plots.draw_figure([run], "distance")
    assert ps[0]["env"] == "pointmaze-tiny"


def test_a_spec_alone_decides_sets_units_and_defaults():
    """Sweeps, plots and old-run defaults ask the spec, not the name's prefix."""
    from ucgr.report import plots
    from ucgr.runs import saved as saved_run
    from ucgr.sweep import plan as sweep

    spec = tasks.register(tasks.TaskSpec(name="gridland-one", family="gridland", description="a made-up task",
                                         build=lambda *a, **k: None, discrete=True, same_eval_sets=True,
                                         distance_unit="furlongs", updates_per_round=7, episode_length=12))
    try:
        assert sweep.same_eval_sets("gridland-one") and sweep.task_available("gridland-one")
        cells = sweep.expand(["gridland-one"], ["crl", "ucgr"], check=False)
        assert [(c.name, c.eval_sets) for c in cells] == [("gridland-one__substate__crl-easy", ("easy",)),
                                                         ("gridland-one__substate__ucgr", ("easy",))]
        assert plots._distance_unit("gridland-one") == "furlongs"
        old = saved_run.with_defaults({"env": "gridland-one"})     # a discrete task: the values it predates
        assert old["sa_encoder"] == "concat" and old["actor_random_goals"] == 0.0
        from ucgr.config import Config, resolve

        assert resolve(Config(env="gridland-one"), spec.discrete).updates_per_round == 7
    finally:
        tasks.unregister("gridland-one")


def _imports(path: Path, top_only: bool = False) -> set:
    """The modules (and module.name) a file imports: anywhere, or (``top_only``) at import time."""
    tree = ast.parse(path.read_text())
    names = set()
    for node in (tree.body if top_only else ast.walk(tree)):
        if isinstance(node, ast.Import):
            names |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
            names |= {f"{node.module}.{a.name}" for a in node.names}
    return names


def test_no_env_module_imports_config():
    files = sorted((SRC / "envs").rglob("*.py"))
    assert len(files) > 5
    for f in files:
        bad = {n for n in _imports(f) if n == "ucgr.config" or n.startswith("ucgr.config.")}
        assert not bad, f"{f.relative_to(SRC)} imports {bad}: ucgr.envs must not depend on ucgr.config"
    # the ground floor imports nothing of ucgr above it when imported (a builder imports its family's
    # module when it is called), and never ucgr.config
    for ground in ("envs/registry.py", "envs/spec.py", "errors.py"):
        top = {n for n in _imports(SRC / ground, top_only=True) if n.startswith("ucgr.")}
        assert all(n.startswith(("ucgr.errors", "ucgr.envs")) for n in top), (ground, top)
        assert not {n for n in _imports(SRC / ground) if n.startswith("ucgr.config")}, ground


def test_importing_config_and_the_cli_loads_no_jax():
    code = ("import sys, ucgr.config, ucgr.cli, ucgr.envs.registry; ucgr.envs.registry.find('pointmaze-u'); "
            "print(sorted(m for m in sys.modules if m.split('.')[0] in ('jax', 'brax', 'navix', 'mujoco') "
            "or m.startswith(('ucgr.envs.point_maze', 'ucgr.envs.ant_maze', 'ucgr.envs.navix.'))"
            "and m != 'ucgr.envs.navix.registry'))")   # the Navix names, which import no JAX
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]", out

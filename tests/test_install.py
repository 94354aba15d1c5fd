"""A fresh resolve works: one task of each family builds and steps with the installed packages, and a
Brax/MuJoCo pair that cannot build the ant is one line naming the installed and supported versions.

A new upstream release that breaks a family fails here, under the family's name, rather than deep
inside a training run (mujoco 4.1 broke Brax 0.14's model builder this way).
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ucgr import cli

from ucgr.envs import deps
from ucgr.errors import ConfigError
from ucgr.envs import make

FAMILIES = {"pointmaze": "pointmaze-u", "navix": "navix-empty-5x5", "antmaze": "antmaze-u"}


@pytest.mark.parametrize("family", FAMILIES)
def test_one_task_of_each_family_builds_and_steps(family):
    task = make(FAMILIES[family], goal="substate")
    state = task.reset(jax.random.PRNGKey(0))
    action = jnp.zeros((), jnp.int32) if task.discrete else jnp.zeros(task.action_dim)
    state, done = jax.jit(task.step)(state, action)
    obs = np.asarray(state.obs)
    assert obs.shape == (task.obs_dim,) and np.isfinite(obs).all(), f"{family}: bad observation after a step"
    assert np.asarray(task.goal_of(state.obs)).shape == (task.goal_dim,)


def test_installed_stack_is_in_the_supported_ranges():
    spec = deps.supported()
    assert spec, "ucgr's requirements are not readable: is the package installed (pip install -e .)?"
    for family, packages in deps.FAMILY_PACKAGES.items():
        for p in packages:
            assert p in spec, f"{p} ({family}) has no supported range in pyproject.toml"
        deps.check_family(family)


def _mujoco_4_1(monkeypatch):
    real = deps.installed
    monkeypatch.setattr(deps, "installed", lambda p: "4.1.0" if p in ("mujoco", "mujoco-mjx") else real(p))


def test_an_out_of_range_mujoco_is_one_line_naming_installed_and_supported(monkeypatch, capsys):
    _mujoco_4_1(monkeypatch)
    with pytest.raises(ConfigError, match=r"mujoco 4\.1\.0 \(supported ==4\.0\.1\)"):
        deps.check_family("antmaze")
    with pytest.raises(SystemExit) as e:
        cli.main(["train", "--env", "antmaze-u"])
    err = capsys.readouterr().err
    assert e.value.code == 2 and len(err.strip().splitlines()) == 1 and "brax 0.14" in err, err
    cli_ok = make("pointmaze-u")  # other families are not refused
    assert cli_ok.name == "pointmaze-u"


def test_a_pair_that_cannot_build_the_model_is_a_config_error(monkeypatch):
    from brax.io import mjcf

    def loads(_xml):
        raise AttributeError("'mujoco._structs.MjModel' object has no attribute 'geom_solmix'")

    monkeypatch.setattr(mjcf, "loads", loads)
    with pytest.raises(ConfigError) as e:
        make("antmaze-u")
    msg = str(e.value)
    assert "\n" not in msg and "geom_solmix" in msg and "mujoco 4.0" in msg and "supported" in msg

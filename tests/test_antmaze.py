"""AntMaze on Brax: the maze model, the start, the goal maps, the evaluation sets, training, renders.

Compiling the ant is slow on a CPU (about a minute per compiled program), so the default run only
compiles the pipeline's reset once (shared by a module fixture); training (every maze and goal space)
and the render command's end-to-end test are marked slow.
"""

import json

import numpy as np
import pytest

# brax is a dependency (pyproject.toml), not an option: a broken import fails the suite, not skips it
import brax  # noqa: E402, F401

from ucgr import cli  # noqa: E402
from ucgr.config import Config, validate  # noqa: E402
from ucgr.errors import ConfigError
from ucgr.envs import ant_maze, make  # noqa: E402
from ucgr.envs.layouts import BUILTIN  # noqa: E402

MAZES = ("u", "big", "hardest")
# Tiny training: 4 envs, 20-step episodes, small nets; compiled once per module.
TINY = dict(method="crl", num_envs=4, unroll_length=4, updates_per_round=2, batch_size=16, hidden=32, layers=2,
            repr_dim=16, prefill_steps=32, buffer_size=1024, num_evals=1, eval_episodes=2, steps=32 + 2 * 16,
            episode_length=20, mega_kde_samples=16, mega_candidates=4, ucgr_subset=4)


@pytest.mark.parametrize("maze", MAZES)
def test_merged_wall_boxes_cover_exactly_the_wall_cells(maze):
    """The walls are fewer boxes than wall cells, fixed to the world, 2 m high, and a point of the
    plane lies in a box exactly when the cell it falls in is a wall (points sampled over the grid)."""
    import mujoco

    lay = BUILTIN[maze]
    model = mujoco.MjModel.from_xml_string(ant_maze.maze_xml(lay))
    boxes = [g for g in range(model.ngeom) if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX]
    assert all(model.geom_bodyid[g] == 0 for g in boxes), "walls are fixed to the world"
    assert len(boxes) == len(ant_maze.wall_boxes(lay)) < int(np.sum(lay.walls))
    pos = np.array([model.geom_pos[g] for g in boxes])
    size = np.array([model.geom_size[g] for g in boxes])
    np.testing.assert_allclose(pos[:, 2], ant_maze.WALL_HEIGHT / 2)
    np.testing.assert_allclose(size[:, 2], ant_maze.WALL_HEIGHT / 2)
    cell = ant_maze.CELL
    rng = np.random.default_rng(0)
    pts = rng.uniform([-cell / 2, -cell / 2], [cell * (lay.height - 0.5), cell * (lay.width - 0.5)], (20000, 2))
    inside = np.all(np.abs(pts[:, None, :] - pos[None, :, :2]) < size[None, :, :2], axis=-1)   # (points, boxes)
    assert inside.sum(1).max() <= 1, "boxes overlap"
    ij = np.round(pts / cell).astype(int)
    np.testing.assert_array_equal(inside.any(1), lay.walls[ij[:, 0], ij[:, 1]])


def test_walls_collide_with_torso_and_feet_and_not_with_the_floor():
    import mujoco

    model = mujoco.MjModel.from_xml_string(ant_maze.maze_xml(BUILTIN["u"]))
    name = lambda g: mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g)
    ids = {name(g): g for g in range(model.ngeom)}
    touch = lambda a, b: bool((model.geom_contype[a] & model.geom_conaffinity[b]) |
                              (model.geom_contype[b] & model.geom_conaffinity[a]))
    wall = ids[ant_maze.wall_name(0, 0)]
    for geom in ("torso_geom",) + ant_maze.FEET:
        assert touch(wall, ids[geom]), geom
    for foot in ant_maze.FEET:
        assert touch(ids["floor"], ids[foot])
        assert not touch(ids["torso_geom"], ids[foot])
    assert not touch(wall, ids["floor"])


@pytest.fixture(scope="module")
def u_tasks():
    return {g: make("antmaze-u", g) for g in ("substate", "full")}


def test_task_facts(u_tasks):
    for g, t in u_tasks.items():
        assert (t.obs_dim, t.action_dim, t.episode_length, t.cell_size) == (29, 8, 1000, 4.0)
        np.testing.assert_allclose(t.start_xy, [4.0, 4.0])
    assert u_tasks["substate"].goal_dim == 2 and u_tasks["full"].goal_dim == 29


def test_goal_maps(u_tasks):
    obs = np.arange(29, dtype=np.float32) * 0.1
    np.testing.assert_allclose(u_tasks["substate"].goal_of(obs), obs[:2])
    np.testing.assert_allclose(u_tasks["full"].goal_of(obs), obs)
    for t in u_tasks.values():
        g = t.goal_of(obs)
        np.testing.assert_allclose(t.goal_xy(g), obs[:2])
        assert bool(t.success(obs, g))
        near = np.asarray(g).copy()
        near[0] += 0.49
        assert bool(t.success(obs, near)) and float(t.distance(obs, near)) == pytest.approx(0.49, abs=1e-5)
        near[0] += 0.02
        assert not bool(t.success(obs, near))
    full = u_tasks["full"]
    far = np.asarray(full.goal_of(obs)).copy()
    far[20] += 3.0   # a joint velocity: same x-y, different full state
    assert bool(full.success(obs, far)) and float(full.full_distance(obs, far)) == pytest.approx(3.0, abs=1e-5)


@pytest.mark.parametrize("maze", MAZES)
def test_evaluation_sets_are_the_layouts_at_4m_cells(maze):
    lay = BUILTIN[maze]
    sub, full = make(f"antmaze-{maze}", "substate"), make(f"antmaze-{maze}", "full")
    standing = np.asarray(sub.brax_sys.init_q, np.float32)
    for s, cells in (("easy", lay.goal_cells), ("hard", lay.hard)):
        xy = 4.0 * np.asarray(cells, np.float32)
        np.testing.assert_allclose(sub.eval_goals[s], xy)
        f = full.eval_goals[s]
        assert f.shape == (len(cells), 29)
        np.testing.assert_allclose(f[:, :2], xy)
        np.testing.assert_allclose(f[:, 2:15], np.broadcast_to(standing[2:], (len(cells), 13)))
        np.testing.assert_allclose(f[:, 15:], 0.0)
    if maze == "u":
        np.testing.assert_allclose(sub.eval_goals["hard"], [[12, 4], [12, 8], [12, 12]])


def test_standing_pose_is_upright():
    t = make("antmaze-u", "full")
    q = np.asarray(t.eval_goals["easy"][0][:15])
    assert 0.2 < q[2] < 1.0
    np.testing.assert_allclose(q[3:7], [1, 0, 0, 0])


def test_unknown_pipeline_is_a_config_error():
    with pytest.raises(ConfigError, match="pipeline must be one of"):
        validate(Config(env="antmaze-u", pipeline="warp"))


@pytest.fixture(scope="module")
def reset_states(u_tasks):
    """Eight start states of antmaze-u (one compilation of the pipeline's init)."""
    import jax

    return jax.jit(jax.vmap(u_tasks["substate"].reset))(jax.random.split(jax.random.PRNGKey(0), 8))


def test_reset_is_at_the_start_cell(reset_states):
    obs = np.asarray(reset_states.obs)
    assert obs.shape == (8, 29)
    assert np.all(np.abs(obs[:, :2] - 4.0) <= ant_maze.RESET_NOISE + 1e-6)
    assert np.all((obs[:, 2] > 0.4) & (obs[:, 2] < 0.7))
    assert len({tuple(o) for o in obs[:, :2].round(5)}) == 8, "start noise differs between envs"
    for o in obs:
        assert BUILTIN["u"].cell_of(o[0], o[1], size=4.0) == BUILTIN["u"].start


def test_brax_html_page_of_states(u_tasks, reset_states, tmp_path):
    from ucgr.report.render import write_html

    x = reset_states.pipeline_state.x
    pos = np.stack([np.asarray(x.pos[e]) for e in range(3)])   # three "frames": three start states
    rot = np.stack([np.asarray(x.rot[e]) for e in range(3)])
    page = write_html(u_tasks["substate"].brax_sys, pos, rot, tmp_path / "p.html").read_text()
    assert "<html" in page.lower() and "{{ system_json_b64 }}" not in page
    assert _frames_in_page(page) == 3


def _frames_in_page(page: str) -> int:
    """Number of frames in the system-and-states JSON that brax.io.html embeds in its page."""
    import base64
    import re
    import zlib

    b64 = re.search(r'var system = "([^"]+)"', page).group(1)
    d = json.loads(zlib.decompress(base64.b64decode(b64)))
    return len(d["states"]["x"])


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    """One tiny antmaze-u substate crl run, trained and rendered (slow: compiles the ant 4 times)."""
    from ucgr.training.driver import run

    out = tmp_path_factory.mktemp("antrun")
    cfg = Config(env="antmaze-u", goal="substate", run_dir=str(out), **TINY)
    result = run(cfg, progress=False)
    from ucgr.report.render import render

    rendered = render(out, episodes=1, steps=6, every=1, echo=lambda *a: None)
    return result, rendered


@pytest.mark.slow
def test_a_few_training_updates_run(tiny_run):
    result, _ = tiny_run
    row = result.rows[-1]
    assert result.env_steps >= 32 + 16
    for k in ("easy/success", "hard/success", "easy/distance", "train/critic_loss"):
        assert np.isfinite(row[k]), k
    assert (result.run_dir / "curriculum" / "eval_001.png").is_file()


@pytest.mark.slow
def test_render_writes_an_html_page_and_a_png(tiny_run):
    _, rendered = tiny_run
    html = rendered["html"].read_text()
    assert "<html" in html.lower() and "{{ system_json_b64 }}" not in html  # the template was filled
    assert _frames_in_page(html) == 2 * 7   # one easy and one hard episode of 6 steps plus the start
    assert rendered["png"].stat().st_size > 1000


def test_render_command_on_a_bad_directory(capsys, tmp_path):
    with pytest.raises(SystemExit) as e:
        cli.main(["render", str(tmp_path)])
    assert e.value.code == 2
    assert "config.json" in capsys.readouterr().err


SLOW_CASES = [(m, g, "crl") for m in MAZES for g in ("substate", "full")] + [("u", "substate", "ucgr"),
                                                                         ("u", "full", "mega")]


@pytest.mark.slow
@pytest.mark.parametrize("maze,goal,method", SLOW_CASES)
def test_training_updates_for_every_maze_and_goal_space(tmp_path, maze, goal, method):
    from ucgr.training.driver import run

    cfg = Config(env=f"antmaze-{maze}", goal=goal, run_dir=str(tmp_path), **{**TINY, "method": method})
    result = run(cfg, progress=False)
    assert np.isfinite(result.rows[-1]["easy/distance"])
    assert np.isfinite(result.rows[-1]["train/critic_loss"])
    if goal == "full":
        assert np.isfinite(result.rows[-1]["easy/full_distance"])
    saved = json.loads((tmp_path / "config.json").read_text())
    assert saved["env"] == f"antmaze-{maze}"


def test_brax_is_imported_only_when_an_ant_task_is_built():
    import subprocess
    import sys

    code = ("import sys, ucgr.cli, ucgr.envs; from ucgr.config import Config, validate; "
            "validate(Config(env='antmaze-hardest', goal='full', pipeline='mjx')); "
            "assert 'brax' not in sys.modules and 'mujoco' not in sys.modules")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_an_ant_thrown_at_a_merged_wall_is_stopped_by_it():
    """The spring pipeline's ant, started at R = cell (1, 1) of the U maze with its torso moving at
    8 m/s towards the wall row i = 0 (whose face is at x = 2 m; sliding friction alone would stop it
    about 3 m on), comes within 1.5 m of the face and stays on the free side for 2 s; the torso
    follows the same path to 1e-3 m as with one box per wall cell and MJX's and Brax's own
    contacts (the walls and the contacts are the same)."""
    import jax
    import jax.numpy as jnp

    from ucgr.envs import ant_contacts

    def torso_path(merge, fast):
        sys, pipe, n_frames = ant_maze.load_system(BUILTIN["u"], "spring", merge)
        substep = ant_contacts.stepper(sys, pipe, fast)
        q = jnp.asarray(sys.init_q).at[:2].set(jnp.array([4.0, 4.0]))
        qd = jnp.zeros(sys.qd_size()).at[0].set(-8.0)

        def step(ps, _):
            ps = jax.lax.fori_loop(0, n_frames, lambda _, p: substep(p, jnp.zeros(8)), ps)
            return ps, ps.q[:3]

        return np.asarray(jax.jit(lambda: jax.lax.scan(step, pipe.init(sys, q, qd), None, length=40)[1])())

    merged = torso_path(True, fast=True)            # as the task runs
    assert 2.0 < merged[:, 0].min() < 3.5, merged[:, 0].min()
    # one box per wall cell with MJX's and Brax's own contacts: the same walls, the same contacts
    np.testing.assert_allclose(merged, torso_path(False, fast=False), atol=1e-3)


def test_sphere_box_contact_is_mjxs():
    """``ant_contacts.sphere_box_contact`` gives MJX's sphere-convex contact (distance, point,
    normal) for spheres around a rotated box, touching, separated and with the centre inside;
    where MJX reports a separated pair (distance 1.0) ours is >= 0, so neither acts."""
    import jax
    import jax.numpy as jnp
    from mujoco.mjx._src import collision_convex, mesh
    from mujoco.mjx._src.collision_types import GeomInfo

    from ucgr.envs.ant_contacts import sphere_box_contact

    rng = np.random.default_rng(0)
    half = jnp.array([2.0, 6.0, 1.0])
    ang = 0.3
    mat = jnp.array([[np.cos(ang), -np.sin(ang), 0], [np.sin(ang), np.cos(ang), 0], [0, 0, 1.0]])
    pos = jnp.array([1.0, -2.0, 1.0])
    local = rng.uniform(-1.3, 1.3, (4000, 3)) * np.asarray(half)
    centres = jnp.asarray(local) @ mat.T + pos
    radii = jnp.asarray(rng.choice([0.08, 0.25], 4000))
    box = mesh.box(GeomInfo(pos[None], mat[None], half[None]))       # batched, as MJX calls it
    box = box.replace(pos=pos, mat=mat, size=half, vert=box.vert[0], face=box.face[0])

    def theirs(c, r):
        return collision_convex._sphere_convex(GeomInfo(c, jnp.eye(3), jnp.array([r, 0.0, 0.0])), box)

    d_t, p_t, n_t = jax.vmap(theirs)(centres, radii)
    d_o, p_o, n_o = jax.vmap(lambda c, r: sphere_box_contact(c, r, pos, mat, half))(centres, radii)
    d_t, p_t, n_t, d_o, p_o, n_o = map(np.asarray, (d_t, p_t, n_t, d_o, p_o, n_o))
    touching = d_t < 0
    assert touching.sum() > 500 and (~touching).sum() > 500
    np.testing.assert_array_equal(d_o < 0, touching)
    np.testing.assert_allclose(d_o[touching], d_t[touching], atol=1e-4)
    np.testing.assert_allclose(p_o[touching], p_t[touching], atol=1e-4)
    np.testing.assert_allclose(n_o[touching], n_t[touching], atol=1e-4)

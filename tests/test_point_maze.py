import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ucgr.envs.layouts import BIG, BUILTIN, HARDEST, U, Layout
from ucgr.envs.point_maze import MAX_SPEED, PointState, make_point_maze

LAYOUTS = [U, BIG, HARDEST]
DIRS = np.array([[1, 0], [-1, 0], [0, 1], [0, -1], [1, 1], [1, -1], [-1, 1], [-1, -1]],
                np.float32)


def _state(pos, vel=None):
    pos = jnp.asarray(pos, jnp.float32)
    vel = jnp.zeros_like(pos) if vel is None else jnp.asarray(vel, jnp.float32)
    obs = jnp.concatenate([pos, vel / MAX_SPEED], axis=-1)
    return PointState(pos=pos, vel=vel, obs=obs)


def _rollout(task, pos0, actions_fn, n_steps):
    """pos0 (B, 2); actions_fn(t) -> (B, 2). Returns positions (T+1, B, 2), vels (T, B, 2)."""

    @jax.jit
    def run(pos0):
        s0 = _state(pos0)

        def body(s, t):
            a = actions_fn(t)
            s2, term = jax.vmap(task.step)(s, a)
            return s2, (s2.pos, s2.vel, s2.obs, term)

        _, (pos, vel, obs, term) = jax.lax.scan(body, s0, jnp.arange(n_steps))
        return pos, vel, obs, term

    pos, vel, obs, term = run(jnp.asarray(pos0, jnp.float32))
    pos = np.concatenate([np.asarray(pos0)[None], np.asarray(pos)], 0)
    return pos, np.asarray(vel), np.asarray(obs), np.asarray(term)


def _in_wall(layout, pos):
    """pos (..., 2) -> bool: inside a wall cell (or outside the grid)."""
    ij = np.round(pos).astype(np.int64)
    i, j = ij[..., 0], ij[..., 1]
    inside = (i >= 0) & (i < layout.height) & (j >= 0) & (j < layout.width)
    w = layout.walls[np.clip(i, 0, layout.height - 1), np.clip(j, 0, layout.width - 1)]
    return ~inside | w


def _starts(layout):
    offs = np.array([-0.3, 0.0, 0.3], np.float32)
    pts = [(i + a, j + b) for i, j in layout.free_cells for a in offs for b in offs]
    return np.array(pts, np.float32)


@pytest.mark.parametrize("layout", LAYOUTS, ids=lambda l: l.name)
def test_walls_solid(layout):
    task = make_point_maze(layout)
    starts = _starts(layout)
    n = len(starts)
    # every start x every direction
    pos0 = np.repeat(starts, len(DIRS), axis=0)
    acts = jnp.asarray(np.tile(DIRS, (n, 1)))
    pos, vel, obs, term = _rollout(task, pos0, lambda t: acts, 200)
    assert not _in_wall(layout, pos).any()
    assert not term.any()
    assert np.isfinite(pos).all()
    speed = np.linalg.norm(vel, axis=-1)
    assert speed.max() <= MAX_SPEED + 1e-6
    assert np.abs(obs[..., 2:]).max() <= 1.0 + 1e-5
    np.testing.assert_allclose(obs[..., :2], pos[1:], atol=0)
    # per-axis displacement stays below max speed (no teleporting through walls)
    assert np.abs(np.diff(pos, axis=0)).max() <= MAX_SPEED + 1e-5


@pytest.mark.parametrize("layout", LAYOUTS, ids=lambda l: l.name)
def test_walls_solid_random_actions(layout):
    task = make_point_maze(layout)
    starts = _starts(layout)
    pos0 = np.repeat(starts, 4, axis=0)
    key = jax.random.PRNGKey(0)
    # piecewise-constant random actions (switch every 10 steps), unclipped on purpose
    table = jax.random.uniform(key, (20, len(pos0), 2), minval=-2.0, maxval=2.0)
    pos, vel, obs, _ = _rollout(task, pos0, lambda t: table[t // 10], 200)
    assert not _in_wall(layout, pos).any()
    assert np.linalg.norm(vel, axis=-1).max() <= MAX_SPEED + 1e-6


def test_dynamics_free_space_and_max_speed():
    task = make_point_maze(HARDEST)
    s = _state([3.0, 3.0])
    s2, term = jax.jit(task.step)(s, jnp.array([0.5, -1.0]))
    np.testing.assert_allclose(s2.vel, [0.025, -0.05], rtol=1e-6)
    np.testing.assert_allclose(s2.pos, [3.025, 2.95], rtol=1e-6)
    np.testing.assert_allclose(s2.obs, [3.025, 2.95, 0.125, -0.25], rtol=1e-6)
    assert s2.obs.dtype == jnp.float32 and s2.obs.shape == (4,)
    assert term.dtype == jnp.bool_ and not bool(term)
    # clipping of the action: 5.0 acts as 1.0
    s3, _ = task.step(s, jnp.array([5.0, 0.0]))
    np.testing.assert_allclose(s3.vel, [0.05, 0.0], rtol=1e-6)
    # speed saturates at MAX_SPEED, reached after 5 steps; crossing a cell takes >= 5 steps
    s = _state([3.0, 1.0])
    xs = [3.0]
    for _ in range(8):
        s, _ = task.step(s, jnp.array([0.0, 1.0]))
        xs.append(float(s.pos[1]))
    assert abs(float(jnp.linalg.norm(s.vel)) - MAX_SPEED) < 1e-6
    assert np.max(np.diff(xs)) <= MAX_SPEED + 1e-6
    # diagonal: norm clipped, not per-axis
    s = _state([3.0, 3.0], [0.2, 0.0])
    s, _ = task.step(s, jnp.array([1.0, 1.0]))
    assert abs(float(jnp.linalg.norm(s.vel)) - MAX_SPEED) < 1e-6


def test_collision_clamps_and_zeroes_velocity():
    task = make_point_maze(U)
    # cell (1, 3): wall at (0, 3) above (-x) and (1, 4) to the right (+y)
    s = _state([1.0, 3.0])
    step = jax.jit(task.step)
    for _ in range(30):
        s, _ = step(s, jnp.array([-1.0, 1.0]))
    np.testing.assert_allclose(s.pos, [0.5 + 0.1, 3.5 - 0.1], atol=1e-6)
    np.testing.assert_allclose(s.vel, [0.0, 0.0], atol=0)


def test_reset():
    for layout in LAYOUTS:
        task = make_point_maze(layout)
        keys = jax.random.split(jax.random.PRNGKey(1), 256)
        s = jax.jit(jax.vmap(task.reset))(keys)
        centre = np.array(layout.cell_center(*layout.start, 1.0))
        np.testing.assert_allclose(task.start_xy, centre)
        d = np.abs(np.asarray(s.pos) - centre)
        assert d.max() <= 0.1 + 1e-6
        assert d.max() > 0.05  # there is noise
        assert (np.asarray(s.vel) == 0).all()
        assert s.obs.shape == (256, 4) and s.obs.dtype == jnp.float32
        np.testing.assert_allclose(s.obs[:, :2], s.pos)


def test_task_fields_substate():
    task = make_point_maze(BIG)
    assert task.name == "pointmaze-big"
    assert task.goal_space == "substate"
    assert (task.obs_dim, task.goal_dim, task.action_dim, task.discrete) == (4, 2, 2, False)
    assert task.full_distance is None
    assert task.layout is BIG
    obs = jnp.array([1.0, 2.0, 0.5, -0.5])
    np.testing.assert_allclose(task.goal_of(obs), [1.0, 2.0])
    np.testing.assert_allclose(task.goal_xy(jnp.array([3.0, 4.0])), [3.0, 4.0])
    np.testing.assert_allclose(task.xy_to_goal(jnp.array([3.0, 4.0])), [3.0, 4.0])
    # batched
    assert task.goal_of(jnp.zeros((7, 4))).shape == (7, 2)
    assert make_point_maze(BIG, name="foo").name == "foo"


def test_task_fields_full():
    task = make_point_maze(U, goal="full")
    assert task.goal_space == "full" and task.goal_dim == 4
    obs = jnp.array([1.0, 2.0, 0.5, -0.5])
    np.testing.assert_allclose(task.goal_of(obs), obs)
    g = jnp.array([1.0, 2.0, 0.0, 0.0])
    np.testing.assert_allclose(task.goal_xy(g), [1.0, 2.0])
    np.testing.assert_allclose(task.xy_to_goal(jnp.array([3.0, 1.0])), [3.0, 1.0, 0.0, 0.0])
    assert task.xy_to_goal(jnp.zeros((5, 2))).shape == (5, 4)
    np.testing.assert_allclose(task.full_distance(obs, g), np.sqrt(0.5), rtol=1e-6)
    assert float(task.distance(obs, g)) == 0.0
    assert bool(task.success(obs, g))  # success ignores velocity


@pytest.mark.parametrize("goal", ["substate", "full"])
@pytest.mark.parametrize("layout", LAYOUTS, ids=lambda l: l.name)
def test_eval_goals(layout, goal):
    task = make_point_maze(layout, goal=goal)
    for key, cells in (("easy", layout.easy), ("hard", layout.hard)):
        g = task.eval_goals[key]
        assert g.dtype == np.float32 and g.shape == (len(cells), task.goal_dim)
        np.testing.assert_allclose(g[:, :2], np.array(cells, np.float32))
        if goal == "full":
            assert (g[:, 2:] == 0).all()


@pytest.mark.parametrize("goal", ["substate", "full"])
def test_success_and_distance(goal):
    task = make_point_maze(U, goal=goal, success_radius=0.25)
    gdim = task.goal_dim
    g = jnp.zeros(gdim).at[:2].set(jnp.array([3.0, 2.0]))
    near = jnp.array([3.15, 2.2, 1.0, 1.0])    # 0.25 away
    far = jnp.array([3.2, 2.2, 0.0, 0.0])      # 0.283 away
    np.testing.assert_allclose(task.distance(near, g), 0.25, rtol=1e-5)
    np.testing.assert_allclose(task.distance(far, g), np.hypot(0.2, 0.2), rtol=1e-5)
    assert bool(task.success(jnp.array([3.1, 2.1, 0.0, 0.0]), g))
    assert not bool(task.success(far, g))
    # batched, under jit
    obs = jnp.stack([near, far, jnp.array([3.0, 2.0, -1.0, 1.0])])
    s = jax.jit(jax.vmap(task.success, in_axes=(0, None)))(obs, g)
    assert s.tolist()[1:] == [False, True]
    assert task.success(obs, g).shape == (3,)
    wide = make_point_maze(U, goal=goal, success_radius=0.5)
    assert bool(wide.success(far, g))


def test_bad_goal_space():
    with pytest.raises(ValueError, match="goal space"):
        make_point_maze(U, goal="velocity")


def test_episode_length_rule():
    # 10 x the longest shortest path to a goal cell (6, 11, 15 cells) + 10
    assert [make_point_maze(m).episode_length for m in (U, BIG, HARDEST)] == [70, 120, 160]
    for lay in BUILTIN.values():
        assert make_point_maze(lay).episode_length == 10 * lay.longest_goal_path() + 10
    assert make_point_maze(U, episode_length=33).episode_length == 33


def test_user_layout_and_hard_reachable_in_time():
    lay = Layout.from_text("#######\n#R...G#\n#######\n", "line")
    task = make_point_maze(lay)
    assert task.episode_length == 10 * 4 + 10
    # full throttle toward the goal reaches it well within the time limit
    s = task.reset(jax.random.PRNGKey(0))
    g = jnp.asarray(task.eval_goals["hard"][0])
    hit = False
    for _ in range(task.episode_length // 2):
        s, _ = task.step(s, jnp.array([0.0, 1.0]))
        hit = hit or bool(task.success(s.obs, g))
    assert hit

"""Navix as Navix draws it (``--navix-layouts random``, the default): a new layout every episode,
each episode's own evaluation goal, evaluation on layouts drawn from keys no training episode uses,
the share of commanded goals reachable in their episode's layout; and the fixed draw of
``--layout-seed`` (``--navix-layouts fixed``)."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

# navix is a dependency (pyproject.toml), not an option: a broken import fails the suite, not skips it
import navix  # noqa: E402, F401

from ucgr import cli, envs  # noqa: E402
from ucgr.config import Config, resolve, validate  # noqa: E402
from ucgr.envs.navix.registry import CHANNEL_MAX, DONE, MAIN_TASKS, NUM_ACTIONS, TAG_WALL, TOGGLE  # noqa: E402
from ucgr.errors import ConfigError  # noqa: E402
from ucgr.envs.base import layout_key  # noqa: E402

from navix_helpers import solve_draws  # noqa: E402

KEYS = jax.random.split(jax.random.PRNGKey(7), 256)
HELD = {"empty": [1, 0, 0], "fourrooms": [1, 0, 0], "doorkey": [0, 1, 0], "keycorridor": [0, 0, 1]}
# distinct maps (the tag of every cell) among the 256 draws: Empty is one fixed map; KeyCorridor
# S3 draws the row of the key's, the player's and the ball's room (2 or 3 rows each)
MAPS = {"navix-empty": 1, "navix-keycorridor-s3r2": 2 ** 3, "navix-keycorridor-s3r3": 3 ** 3}
# a 4-step episode in an 8-step unroll: the rollout ends as the second episodes start
SMALL = dict(num_envs=8, unroll_length=8, updates_per_round=1, batch_size=16, hidden=16, layers=1, repr_dim=8,
             prefill_steps=16, buffer_size=256, num_evals=1, eval_episodes=4, steps=16 + 64, episode_length=4)


def _family(name):
    return name.split("-")[1]


@pytest.fixture(scope="module")
def tasks():
    return {name: envs.make(name) for name in MAIN_TASKS}


@pytest.fixture(scope="module")
def starts(tasks):
    return {name: jax.jit(jax.vmap(t.reset))(KEYS) for name, t in tasks.items()}


@pytest.mark.parametrize("name", MAIN_TASKS)
def test_resets_with_different_keys_draw_different_layouts(tasks, starts, name):
    """256 keys: as many draws as Navix makes (Empty one; FourRooms, with its random start and goal,
    a different one for every key); under ``fixed`` every key gives the draw of layout_seed 0."""
    obs = np.asarray(starts[name].obs)
    tags = np.round(obs.reshape(len(obs), -1, 3)[..., 0] * CHANNEL_MAX[0]).astype(int)
    draws, maps = len({o.tobytes() for o in obs}), len({m.tobytes() for m in tags})
    if name == "navix-empty":
        assert draws == maps == 1 and not tasks[name].drawn
    elif name in MAPS:
        assert maps == MAPS[name] and draws > 200, (draws, maps)   # colours are drawn too
    else:
        assert maps > 100 and draws > 100, (draws, maps)
    fixed = envs.make(name, navix_layouts="fixed")
    assert len({o.tobytes() for o in np.asarray(jax.jit(jax.vmap(fixed.reset))(KEYS[:8]).obs)}) == 1


@pytest.mark.parametrize("name", MAIN_TASKS)
def test_the_evaluation_goal_follows_the_layout(tasks, starts, name):
    """Each draw's evaluation goal sits on that draw's goal tile (KeyCorridor: the ball's cell), as
    Navix's own state places it, holding what the task needs; no draw starts solved."""
    t, s = tasks[name], starts[name]
    target = np.asarray(s.timestep.state.entities["goal"].position).reshape(len(KEYS), 2)
    if not t.drawn:   # Empty: one map, one goal tile (the far corner) for every key, the fixed goal on it
        assert len({tuple(c) for c in target}) == 1
        goal = np.asarray(t.eval_goals["easy"][0])
        np.testing.assert_array_equal(goal[:2], target[0])
        np.testing.assert_array_equal(goal[2:5], HELD["empty"])
        goals = np.broadcast_to(goal, (len(KEYS), len(goal)))
        assert not np.asarray(jax.jit(jax.vmap(t.success))(s.obs, jnp.asarray(goals))).any()
        return
    goals = np.asarray(jax.jit(jax.vmap(t.episode_goal))(s))
    np.testing.assert_array_equal(goals[:, :2], target)
    np.testing.assert_array_equal(goals[:, 2:5], np.broadcast_to(HELD[_family(name)], (len(goals), 3)))
    cells = len({tuple(g) for g in goals[:, :2]})
    if _family(name) == "fourrooms":
        assert cells > 100
    elif _family(name) == "doorkey":
        assert cells == 1                             # its goal tile is always the far corner
    else:
        assert cells == int(name[-1])                 # the ball room's row, of 2 or 3
    assert not np.asarray(jax.jit(jax.vmap(t.success))(s.obs, jnp.asarray(goals))).any()
    assert t.goal_dim == 5 and t.eval_goals["easy"].shape == (1, 5)   # cell+held: the drawn-layout default


@pytest.fixture(scope="module")
def solved():
    """``solve_draws(name, KEYS)`` per task, computed once for the tests that read it."""
    cache = {}

    def get(name):
        if name not in cache:
            cache[name] = solve_draws(name, KEYS)
        return cache[name]
    return get


@pytest.mark.parametrize("name", [n for n in MAIN_TASKS if n != "navix-empty"])
def test_the_scripted_planner_solves_every_draw_in_the_real_dynamics(tasks, solved, name):
    """The planner's script of each of 256 draws, replayed through the task's step (all draws in one
    vmapped scan), first solves the task at its last action: at that draw's evaluation goal."""
    t = tasks[name]
    start, plans, obs = solved(name)
    np.testing.assert_array_equal(start.obs, np.asarray(jax.jit(jax.vmap(t.reset))(KEYS).obs))
    goals = jax.jit(jax.vmap(t.episode_goal))(jax.tree.map(jnp.asarray, start))
    succ = np.asarray(jax.jit(jax.vmap(jax.vmap(t.success, (0, None))))(jnp.asarray(obs), goals))
    ends = np.array([len(p) for p in plans])
    assert succ.any(1).all() and (succ.argmax(1) == ends - 1).all()


DRAWN = [n for n in MAIN_TASKS if n != "navix-empty"] + ["navix-doorkey-5x5"]


@pytest.fixture(scope="module")
def every_state(solved):
    """``_every_state`` per task, computed once for the codings' tests (the states do not depend on
    what the networks see of them)."""
    cache = {}

    def get(name):
        if name not in cache:
            cache[name] = _every_state(envs.make(name), solved(name))
        return cache[name]
    return get


def _every_state(t, solved_draws):
    """The observations of 256 draws (``solved_draws``: ``solved(name)``), every state along their
    scripted solutions, then 16 random actions on from each end (drops included): (n, obs_dim)."""
    start, plans, obs = solved_draws
    acts = np.full(obs.shape[:2], DONE, np.int32)
    for i, p in enumerate(plans):
        acts[i, :len(p)] = p

    def run(st, a, key):
        """The plans replayed (their end states), then 16 random actions from each end."""
        def body(s, x):
            return jax.vmap(t.step)(s, x)[0], None

        def wander(s, k):
            s2 = jax.vmap(t.step)(s, jax.random.randint(k, (len(KEYS),), 0, NUM_ACTIONS))[0]
            return s2, s2.obs
        s_end = jax.lax.scan(body, st, a.T)[0]
        return s_end.obs, jax.lax.scan(wander, s_end, jax.random.split(key, 16))[1]

    solved_end, after = jax.jit(run)(jax.tree.map(jnp.asarray, start), jnp.asarray(acts), jax.random.PRNGKey(3))
    np.testing.assert_array_equal(np.asarray(solved_end), obs[:, -1])
    every = np.concatenate([np.asarray(start.obs)[:, None], obs, np.asarray(after).swapaxes(0, 1)], 1)
    return every.reshape(-1, every.shape[-1])


@pytest.mark.parametrize("name", DRAWN)
def test_the_cells_coding_is_invertible_on_256_draws_and_the_states_after_them(every_state, name):
    """``--navix-obs cells`` carries what ``onehot`` does: every cell's tag, colour and state is
    recovered from it, on 256 draws (other keys than the coding read its value sets from) and every
    state along their scripted solutions (the player moved and turned, the key picked up, doors
    unlocked and opened, the ball picked up), then 16 random actions on from each end (drops
    included). It is a quarter of ``onehot``'s width or less, and a wall in every draw is no input."""
    from ucgr.envs.navix.build import build_task
    from ucgr.envs.navix.features import cell_codes
    from ucgr.envs.navix.task import cells_coding_of

    t = envs.make(name, navix_obs="cells")
    built, coding = build_task(name, 0), cells_coding_of(name, 0, True)
    H, W = built.H, built.W
    every = every_state(name)
    x = np.asarray(jax.jit(t.obs_features)(jnp.asarray(every)))
    assert x.shape == (len(every), coding.n_units) and set(np.unique(x)) <= {0.0, 1.0}
    np.testing.assert_array_equal(coding.decode(x), cell_codes(every, H, W, np))
    onehot = envs.make(name, navix_obs="onehot").obs_features(jnp.asarray(every[:1])).shape[-1]
    assert coding.n_units <= onehot / 4, (coding.n_units, onehot)
    rows, cols = np.divmod(np.asarray(coding.kept), W)
    assert rows.min() > 0 and cols.min() > 0 and rows.max() < H - 1 and cols.max() < W - 1   # no border cell


@pytest.mark.parametrize("name", DRAWN)
def test_the_view_is_the_grid_turned_with_the_player(every_state, name):
    """``--navix-obs view`` shows the 7 x 7 cells ahead of the player as MiniGrid draws them: the
    grid, walled round, turned so that the player faces up, the player in the middle of the bottom
    row (a reference built by rotating the grid, not from the coding's offsets), on every state of
    the cells test. Each view cell has one tag unit set or none (floor), and a door's state units
    read its state; after the view come the player's row, column, direction and what it holds.
    ``cells+view`` is the ``cells`` map followed by the view."""
    from ucgr.envs.navix.build import build_task
    from ucgr.envs.navix.features import VIEW_SIZE, ViewCoding, cell_codes, player_features
    from ucgr.envs.navix.registry import TAG_DOOR, TAG_FLOOR, WALL_COLOUR
    from ucgr.envs.navix.task import cells_coding_of

    t = envs.make(name, navix_obs="view")
    built, view = build_task(name, 0), ViewCoding(cells_coding_of(name, 0, True))
    H, W, V = built.H, built.W, VIEW_SIZE
    every = every_state(name)[::7]
    codes = cell_codes(every, H, W, np).reshape(-1, H, W, 3)
    ref = []
    for g in codes:
        pad = np.zeros((H + 2 * V, W + 2 * V, 3), np.int32)
        pad[...] = (TAG_WALL, WALL_COLOUR, 0)
        pad[V:V + H, V:V + W] = g
        r, c = np.argwhere(g[..., 0] == 10)[0] + V
        # np.rot90 turns counter-clockwise: facing east (0) the east side goes up, one turn
        k = (int(g[r - V, c - V, 2]) + 1) % 4
        turned = np.rot90(pad, k)
        mark = np.zeros(pad.shape[:2])
        mark[r, c] = 1
        (tr, tc), = np.argwhere(np.rot90(mark, k) > 0)   # where the player is in the turned grid
        win = turned[tr - V + 1:tr + 1, tc - V // 2:tc + V // 2 + 1].reshape(V * V, 3)
        ref.append(np.delete(win, V * V - 1 - V // 2, axis=0))
    ref = np.stack(ref)
    seen = np.asarray(jax.jit(view.seen)(jnp.asarray(every)))
    np.testing.assert_array_equal(seen[..., 0], ref[..., 0])
    door = ref[..., 0] == TAG_DOOR
    np.testing.assert_array_equal(seen[..., 2][door], ref[..., 2][door])
    x = np.asarray(jax.jit(t.obs_features)(jnp.asarray(every)))
    assert x.shape[-1] == view.n_units + H + W + 4 + 3 + len(built.door_cells)
    cells = x[:, :view.n_units].reshape(len(every), V * V - 1, -1)
    n_tags = len(view.tag_vals)
    tag_units = cells[..., :n_tags]
    assert tag_units.sum(-1).max() == 1
    read = np.where(tag_units.any(-1), view.tag_vals[tag_units.argmax(-1)], TAG_FLOOR)
    np.testing.assert_array_equal(read, ref[..., 0])
    (varied, vs) = view.chans[1]
    if len(vs):   # the doors' states, after the tag units and the colour units
        at = n_tags + len(view.chans[0][1])
        np.testing.assert_array_equal(np.asarray(vs)[cells[..., at:at + len(vs)].argmax(-1)][door], ref[..., 2][door])
    np.testing.assert_array_equal(x[:, view.n_units:view.n_units + H + W + 4],
                                  np.asarray(player_features(jnp.asarray(every), H, W)))
    both = np.asarray(jax.jit(envs.make(name, navix_obs="cells+view").obs_features)(jnp.asarray(every)))
    cells_x = np.asarray(jax.jit(envs.make(name, navix_obs="cells").obs_features)(jnp.asarray(every)))
    np.testing.assert_array_equal(both, np.concatenate([cells_x, x[:, :view.n_units]], -1))   # cells+view: both maps


def test_doorkey_full_goals_and_door_flags_mean_the_same_in_every_layout():
    """With ``cell+held+doors`` on drawn layouts a door flag counts open doors, wherever the door is:
    0 until the script's toggle and 1 after it, in each draw (the player in the doorway too); a full
    goal's evaluation goal is solved where the substate one is."""
    name, keys = "navix-doorkey-5x5", KEYS[:64]
    doors = envs.make(name, navix_goal="cell+held+doors")
    full = envs.make(name, "full")
    start, plans, obs = solve_draws(name, keys)
    rows = {int(r) for r in np.asarray(start.timestep.state.entities["door"].position).reshape(-1, 2)[:, 0]}
    assert len(rows) == 3                                  # the door is on every row of its wall
    flags = np.asarray(jax.jit(jax.vmap(jax.vmap(doors.goal_of)))(jnp.asarray(obs)))[..., 5]
    for i, p in enumerate(plans):
        toggled = p.index(TOGGLE)
        assert (flags[i, :toggled] == 0).all() and (flags[i, toggled:len(p)] == 1).all()
    s = jax.tree.map(jnp.asarray, start)
    for t in (doors, full):
        goals = jax.jit(jax.vmap(t.episode_goal))(s)
        last = jnp.asarray(obs[np.arange(len(plans)), [len(p) - 1 for p in plans]])
        assert np.asarray(jax.jit(jax.vmap(t.success))(last, goals)).all()


def test_no_evaluation_key_is_a_training_key():
    """Training resets take keys whose last word is even, evaluation resets keys whose last word is
    odd (``envs.base.layout_key``), so the two sets are disjoint; every reset of a training run goes through
    them: the keys of its fresh envs, every step of its rollouts and its evaluation, recorded at run
    time (the training rounds' rollouts are the prefill's, with the policy's actions)."""
    raw = jax.random.split(jax.random.PRNGKey(3), 4096)
    train, ev = (np.asarray(layout_key(raw, evaluation=e)) for e in (False, True))
    assert (train[:, 1] % 2 == 0).all() and (ev[:, 1] % 2 == 1).all()
    np.testing.assert_array_equal(train[:, 0], np.asarray(raw)[:, 0])
    np.testing.assert_array_equal(train[:, 1] >> 1, ev[:, 1] >> 1)    # the rest of each key is kept
    from ucgr.training.trainer import make_train

    tr = make_train(Config(env="navix-doorkey-5x5", method="crl", **SMALL))
    seen = {"phase": "train", "train": [], "eval": []}
    real = tr.task.reset

    def spy(key):
        jax.debug.callback(lambda k: seen[seen["phase"]].append(np.asarray(k).reshape(-1, 2)), key)
        return real(key)

    tr.task = dataclasses.replace(tr.task, reset=spy)
    c = jax.jit(tr.init)(jax.random.PRNGKey(0))
    jax.effects_barrier()
    seen["phase"] = "eval"
    jax.block_until_ready(jax.jit(tr.evaluate)(c))
    jax.effects_barrier()
    train_keys, eval_keys = (np.concatenate(seen[p]) for p in ("train", "eval"))
    E, T = SMALL["num_envs"], SMALL["unroll_length"]
    assert len(train_keys) == E * (1 + T * tr.cfg.prefill_rounds)      # fresh, then every step
    assert len(eval_keys) == SMALL["eval_episodes"] * len(tr.eval_policies)
    assert (train_keys[:, 1] % 2 == 0).all() and (eval_keys[:, 1] % 2 == 1).all()
    assert not {k.tobytes() for k in train_keys} & {k.tobytes() for k in eval_keys}


def test_crl_commands_each_episode_its_own_evaluation_goal():
    """On drawn layouts crl's envs command their own episode's evaluation goal from the first
    training episode on, and a new one with every new layout, whatever the round's proposal."""
    from ucgr.training.trainer import make_train

    tr = make_train(Config(env="navix-fourrooms", method="crl", on_reach="stay", **SMALL))
    own = jax.jit(jax.vmap(tr.task.episode_goal))
    c = jax.jit(tr.init)(jax.random.PRNGKey(1))
    assert int(c.carry.t[0]) == 0                                        # the prefill ended at an episode's start
    np.testing.assert_array_equal(np.asarray(c.carry.goal), np.asarray(own(c.carry.env)))
    c = jax.jit(lambda c: tr.rollout(c, jnp.zeros_like(c.carry.goal), jax.random.PRNGKey(2), True))(c)
    goals = np.asarray(c.carry.goal)
    np.testing.assert_array_equal(goals, np.asarray(own(c.carry.env)))   # two episodes later, at a third's start
    np.testing.assert_array_equal(goals, np.asarray(c.carry.episode_goal))
    assert len({tuple(g) for g in goals}) > 1                      # eight layouts, their own goals
    assert int(c.monitor.cmd.count) == 2 * SMALL["num_envs"] and float(c.monitor.cmd.reachable) == int(c.monitor.cmd.count)


def test_commanded_reachable_is_the_share_of_goals_off_the_walls_of_their_layout():
    """As their second episodes start, half the envs are commanded the opening of the wall across
    row 9 of their own new layout (column 1-8, drawn per layout), half another cell of that wall:
    reachable exactly for the first half, whatever the layout of the build draw has there."""
    from ucgr.training.trainer import make_train

    cfg = Config(env="navix-fourrooms", method="achieved", on_reach="stay", **{**SMALL, "episode_length": 8})
    tr = make_train(cfg)
    E, H, W = SMALL["num_envs"], tr.task.layout.height, tr.task.layout.width
    c = tr.fresh(jax.random.PRNGKey(2))
    roll = jax.jit(lambda c, pending: tr.rollout(c, pending, jax.random.PRNGKey(3), True))

    def row9(env):
        return np.round(np.asarray(env.obs).reshape(E, H, W, 3)[:, 9, 1:9, 0] * CHANNEL_MAX[0]) != TAG_WALL

    opening = 1 + row9(roll(c, c.carry.goal).carry.env).argmax(1)            # the layouts its episodes start next
    cols = np.where(np.arange(E) % 2 == 0, opening, 1 + opening % 8)
    pending = jnp.asarray([[9.0, col, 1.0, 0.0, 0.0] for col in cols])
    c = roll(c, pending)
    assert (row9(c.carry.env).sum(1) == 1).all() and (1 + row9(c.carry.env).argmax(1) == opening).all()
    assert int(c.monitor.cmd.count) == E and float(c.monitor.cmd.reachable) == E / 2


# ------------------------------------------------------------------ settings
def test_the_defaults_follow_the_layouts_and_an_explicit_setting_wins():
    """Navix tasks default to random layouts; where layouts are drawn the networks see the map and a
    substate goal is the cell and what is held; a fixed map (and Empty, one map) keeps the compact
    input and the door flags. Other tasks have no layouts setting."""
    def got(**kw):
        r = resolve(validate(Config(**kw)), True)
        return r.navix_layouts, r.navix_obs, r.navix_goal

    drawn_obs = "view"   # the README: "random: view, cell+held; fixed: compact, cell+held+doors"
    assert got(env="navix-doorkey") == ("random", drawn_obs, "cell+held")
    assert got(env="navix-doorkey", navix_layouts="fixed") == ("fixed", "compact", "cell+held+doors")
    assert got(env="navix-empty") == ("random", "compact", "cell+held+doors")
    assert got(env="navix-doorkey", goal="full") == ("random", drawn_obs, "cell+held+doors")
    assert got(env="navix-doorkey", navix_obs="scaled", navix_goal="cell+held+doors") == (
        "random", "scaled", "cell+held+doors")
    assert resolve(validate(Config(env="pointmaze-u")), False).navix_layouts is None
    assert Config().navix_layouts is None and Config().navix_obs is None
    t = envs.make("navix-doorkey-5x5")
    assert t.drawn and t.goal_dim == 5 and t.obs_features(t.reset(KEYS[0]).obs).shape[-1] > 25 * 11
    empty, fixed = envs.make("navix-empty"), envs.make("navix-empty", navix_layouts="fixed")
    assert (empty.goal_dim, empty.obs_dim, empty.drawn) == (fixed.goal_dim, fixed.obs_dim, False)
    np.testing.assert_array_equal(empty.eval_goals["easy"], fixed.eval_goals["easy"])


def test_a_navix_run_saved_before_the_setting_reads_as_fixed():
    from ucgr.runs.saved import saved_config

    for env, saved_as, want in (("navix-doorkey", None, "fixed"), ("navix-doorkey", "random", "random"),
                                ("pointmaze-u", None, None)):
        saved = {k: v for k, v in Config(env=env).to_dict().items() if k != "navix_layouts"}
        if saved_as:
            saved["navix_layouts"] = saved_as
        assert saved_config(saved).navix_layouts == want, (env, saved_as)


def test_a_drawn_navix_run_saved_before_view_was_the_default_reads_as_onehot():
    """Runs that left ``--navix-obs`` unset on drawn layouts ran with ``onehot`` until ``view`` became
    the default: read without a recorded value they are ``onehot`` runs, with one the value it
    records; a fixed map keeps ``compact``, and a run that set its input keeps it."""
    from ucgr.runs.saved import effective_settings, saved_config

    base = {k: v for k, v in Config(env="navix-doorkey").to_dict().items()}
    cases = ((dict(base, navix_layouts="random"), "onehot"),
             (dict(base, navix_layouts="random", resolved={"navix_obs": "view"}), "view"),
             (dict(base, navix_layouts="random", resolved={"gamma": 0.9}), "onehot"),
             (dict(base, navix_layouts="random", navix_obs="cells"), "cells"),
             (dict(base, navix_layouts="fixed"), "compact"),
             ({k: v for k, v in base.items() if k != "navix_layouts"}, "compact"),   # predates layouts: fixed
             (dict(base, env="navix-empty", navix_layouts="random"), "compact"))
    for saved, want in cases:
        assert effective_settings(saved)["navix_obs"] == want, saved
    old = saved_config(dict(base, navix_layouts="random"))
    assert old.navix_obs == "onehot"                                   # a resume trains on as it did
    new = saved_config(dict(base, navix_layouts="random", resolved={"navix_obs": "view"}))   # as read_run gives it
    assert resolve(validate(new), True).navix_obs == "view"
    assert resolve(validate(Config(env="navix-doorkey")), True).navix_obs == "view"


def _cli(capsys, argv):
    with pytest.raises(SystemExit) as e:
        cli.main(argv)
    return e.value.code, capsys.readouterr().err


@pytest.mark.parametrize("argv,needle", [
    (["--env", "navix-doorkey", "--navix-layouts", "bogus"], "'random', 'fixed'"),
    (["--env", "pointmaze-u", "--navix-layouts", "random"], "only for Navix tasks"),
    (["--env", "navix-doorkey", "--navix-obs", "compact"], "codes one fixed map"),
    (["--env", "navix-doorkey", "--layout-seed", "2"], "picks the one layout of --navix-layouts fixed"),
])
def test_bad_layouts_settings_are_one_line_exit_2_before_compiling(capsys, monkeypatch, argv, needle):
    import ucgr.training.driver
    import ucgr.training.trainer

    boom = lambda *a, **k: (_ for _ in ()).throw(AssertionError("compiled"))   # noqa: E731
    monkeypatch.setattr(ucgr.training.trainer, "make_train", boom)
    monkeypatch.setattr(ucgr.training.driver, "run", boom)
    code, err = _cli(capsys, ["train", *argv])
    assert code == 2 and len(err.strip().splitlines()) == 1 and needle in err, err


def test_train_on_random_fourrooms_trains_and_evaluates(tmp_path):
    """``ucgr train --env navix-fourrooms --navix-layouts random`` with a tiny budget: two rows of
    metrics, success a proportion of the evaluation episodes, every crl command reachable."""
    import json

    d = tmp_path / "run"
    flags = {"env": "navix-fourrooms", "navix-layouts": "random", "method": "crl", "num-envs": 8, "unroll-length": 8,
             "updates-per-round": 1, "batch-size": 16, "hidden": 16, "layers": 1, "repr-dim": 8,
             "prefill-steps": 64, "buffer-size": 1024, "num-evals": 2, "eval-episodes": 8, "steps": 64 + 2 * 64,
             "episode-length": 8, "run-dir": d}
    cli.main(["train", "--quiet", *[a for k, v in flags.items() for a in (f"--{k}", str(v))]])
    rows = [json.loads(line) for line in (d / "metrics.jsonl").read_text().splitlines()]
    assert [r["eval"] for r in rows] == [1, 2]
    for r in rows:
        assert r["easy/success"] in {i / 8 for i in range(9)} and r["curriculum/commanded_reachable"] == 1.0
        assert r["curriculum/goals_commanded"] > 0
    assert json.loads((d / "config.json").read_text())["navix_layouts"] == "random"
    # the render runs evaluation layouts, each episode towards its own goal, each drawn over its own walls
    from ucgr.report.render import render

    out = render(d, episodes=3, echo=lambda *_: None)
    assert out["png"].is_file() and set(out["success"]) == {"easy", "hard"}
    assert len({tuple(g) for g in out["goals"].tolist()}) > 1


def test_layout_of_draws_each_start_over_its_own_walls(tasks, starts):
    """``Task.layout_of``: a start observation's Layout has that draw's walls and its start cell."""
    t, obs = tasks["navix-fourrooms"], np.asarray(starts["navix-fourrooms"].obs[:16])
    grids = set()
    for o in obs:
        lay = t.layout_of(o)
        tags = np.round(o.reshape(t.layout.height, t.layout.width, 3)[..., 0] * CHANNEL_MAX[0]).astype(int)
        assert np.array_equal(np.array([[ch == "#" for ch in row] for row in lay.grid]), tags == TAG_WALL)
        assert lay.grid[int(o.reshape(-1, 3)[:, 0].argmax() // lay.width)].count("R") == 1
        grids.add(lay.grid)
    assert len(grids) > 8 and envs.make("navix-fourrooms", navix_layouts="fixed").layout_of is None


# ------------------------------------------------------------------ the fixed draw of --layout-seed
def test_layout_seed_builds_another_layout_and_is_refused_where_it_does_not_apply():
    from ucgr.training.trainer import make_train

    base = make_train(Config(env="navix-doorkey", navix_layouts="fixed")).task
    other = make_train(Config(env="navix-doorkey", layout_seed=3, navix_layouts="fixed")).task
    assert base.layout.grid != other.layout.grid
    assert other.layout.name.endswith("seed3")
    assert envs.make("navix-doorkey", layout_seed=3, navix_layouts="fixed").layout.grid == other.layout.grid
    with pytest.raises(ConfigError, match="only for Navix"):
        validate(Config(env="pointmaze-u", layout_seed=1))
    with pytest.raises(ConfigError, match="layout_seed must be >= 0"):
        validate(Config(env="navix-doorkey", layout_seed=-1))


def test_layout_seed_whose_start_is_the_goal_is_a_clear_error():
    """FourRooms' fixed draw of layout_seed 19 (Navix 0.7.4 samples the start and the goal cell with
    replacement, and draws the same cell here): a ConfigError that says so, not a task solved at reset."""
    from ucgr.envs import registry as tasks

    with pytest.raises(ConfigError, match=r"^navix-fourrooms with layout_seed=19: start and goal coincide; "
                                          r"use another layout_seed$"):
        tasks.build("navix-fourrooms", layout_seed=19, navix_layouts="fixed")


# Slow (about 12 s on two cores: the trainer's task is built and its rollout compiled).
@pytest.mark.slow
def test_one_environments_successive_episodes_get_new_layouts():
    """The training rollout resets an env that ends its episode on a new draw: env 0's start states of
    thirteen successive FourRooms episodes (an episode per 4-step rollout) are thirteen draws, and their
    walls are not one map."""
    from ucgr.training.trainer import make_train

    tr = make_train(Config(env="navix-fourrooms", method="crl", on_reach="stay", stagger=False,
                           **{**SMALL, "unroll_length": 4, "episode_length": 4}))
    H, W = tr.task.layout.height, tr.task.layout.width
    c = jax.jit(tr.fresh)(jax.random.PRNGKey(1))
    roll = jax.jit(lambda c, k: tr.rollout(c, c.carry.goal, k, False))   # random actions: a small program
    starts = []
    for k in jax.random.split(jax.random.PRNGKey(2), 13):
        assert int(c.carry.t[0]) == 0   # env 0 at the start of an episode
        starts.append(np.asarray(c.carry.env.obs[0]))
        c = roll(c, k)
    assert all(not np.array_equal(a, b) for a, b in zip(starts, starts[1:]))   # each episode a new draw
    assert len({o.tobytes() for o in starts}) == len(starts)
    walls = {(np.round(o.reshape(H, W, 3)[..., 0] * CHANNEL_MAX[0]) == TAG_WALL).tobytes() for o in starts}
    assert len(walls) > len(starts) // 2, len(walls)


def test_doorkey_5x5_evaluates_on_new_keys_whose_layouts_training_also_drew(tasks):
    """What "evaluation on layouts no training episode used" means (docs/navix.md): the evaluation
    resets' keys are never training keys; where a task has fewer layouts than a run has episodes
    (DoorKey-5x5: 6 start states in 256 draws) their layouts are the training ones. FourRooms, with
    one draw per key, evaluates on draws no training reset of these keys made."""
    raw = jax.random.split(jax.random.PRNGKey(7), 256)
    for name, n in (("navix-doorkey-5x5", 6), ("navix-fourrooms", 256)):
        t = tasks.get(name) or envs.make(name)
        train = {o.tobytes() for o in np.asarray(jax.jit(jax.vmap(t.train_reset))(raw).obs)}
        ev = [o.tobytes() for o in np.asarray(jax.jit(jax.vmap(t.eval_reset))(raw).obs)]
        assert len(train) == n and len(set(ev)) == n, (name, len(train), len(set(ev)))
        shared = sum(o in train for o in ev)
        assert shared == (len(ev) if n < len(raw) else 0), (name, shared)

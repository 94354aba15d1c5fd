"""Navix gridworld tasks: observations, goal maps, scripted solutions, no termination, jit/vmap.

Hand-checked facts: the fixed layouts (layout_seed=0) of Navix 0.7.4; drawn ones: test_navix_layouts.py.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

# navix is a dependency (pyproject.toml), not an option: a broken import fails the suite, not skips it
import navix  # noqa: E402, F401

from ucgr import envs  # noqa: E402
from ucgr.config import Config  # noqa: E402
from ucgr.errors import ConfigError
from ucgr.envs.navix.build import build_task, replay, solution  # noqa: E402
from ucgr.envs.navix.features import onehot_features  # noqa: E402
from ucgr.envs.navix.registry import (CHANNEL_MAX, MAIN_TASKS, TAG_DOOR, TAG_GOAL, TAG_KEY, TAG_PLAYER,  # noqa: E402
                                      TAG_WALL, default_episode_length, navix_id)

L, R, F, PICK, DROP, TOGGLE, DONE = range(7)
FIXED = "fixed"   # these tests check the one draw of layout_seed 0

# Hand-written solutions of the fixed layouts (see the pictures in the tests below).
EMPTY_SOLUTION = [F] * 5 + [R] + [F] * 5
DOORKEY_SOLUTION = [R, F, PICK,                  # face the key from (2, 1), pick it up
                    L, F, R, F, L, TOGGLE,       # to (3, 2) facing east, unlock the door (3, 3)
                    F, F, F, F, R, F, F, F]      # through the door, down to the goal (6, 6)
KC32_SOLUTION = [R, R, F, F, R, TOGGLE, F, PICK,  # open (3, 2), pick up the key at (3, 1)
                 R, R, F, L, F, F, R, TOGGLE, F,  # back up the corridor, unlock (1, 4), step in
                 R, R, DROP, L, L, PICK]          # drop the key on (1, 3), pick up the ball (1, 5)
# FourRooms: the start (8, 11) faces west; the goal tile is (7, 3), in the room to the west, through
# the gap in the wall at (5, 9)
FOURROOMS_SOLUTION = [R, F, F, F,                 # north to (5, 11)
                      L] + [F] * 8 + [            # west through the gap (5, 9) to (5, 3)
                      L, F, F]                    # south to the goal tile (7, 3)
# KeyCorridor S3R3: the start (3, 3) faces north; the key lies at (1, 1) behind the closed door (1, 2),
# the ball at (1, 5) behind the locked door (1, 4)
KC33_SOLUTION = [F, F, L, TOGGLE, F, PICK,        # up to (1, 3), open (1, 2), step in, pick up the key
                 L, L, F, TOGGLE, F,              # back east to (1, 3), unlock (1, 4), step in
                 R, R, DROP, R, R, PICK]          # drop the key on (1, 3), pick up the ball (1, 5)


@pytest.fixture(scope="module")
def tasks():
    out = {}
    for name in MAIN_TASKS:
        out[name, "substate"] = envs.make(name, "substate", navix_layouts=FIXED)
        out[name, "full"] = envs.make(name, "full", navix_layouts=FIXED)
    return out


def _sym(obs, task):
    lay = task.layout
    return np.round(np.asarray(obs).reshape(lay.height, lay.width, 3) * CHANNEL_MAX).astype(int)


def _vsuccess(t):
    return jax.jit(jax.vmap(t.success, (0, None)))


def _player(state):
    p = state.timestep.state.get_player()
    return tuple(int(v) for v in np.asarray(p.position)), int(p.direction), int(p.pocket)


# ------------------------------------------------------------------ registry
def test_registry_names_and_lengths():
    for name in MAIN_TASKS:
        assert name in envs.TASKS and envs.TASKS[name][1] == ("substate", "full")
    for name in ("navix-empty-16x16", "navix-doorkey-5x5", "navix-keycorridor-s6r3", "navix-empty-8x8"):
        envs.check_task(Config(env=name, goal="full"))
    for bad in ("navix-empty-7x7", "navix-keycorridor-s3r4", "navix-doorkey-random-8x8"):
        with pytest.raises(ConfigError):
            envs.check_task(Config(env=bad))
    assert navix_id("navix-keycorridor-s3r2") == "Navix-KeyCorridorS3R2-v0"
    assert navix_id("navix-empty-16x16") == "Navix-Empty-16x16-v0"
    lengths = {"navix-empty": 256, "navix-empty-16x16": 1024, "navix-fourrooms": 100, "navix-doorkey": 640,
               "navix-doorkey-5x5": 250, "navix-keycorridor-s3r2": 270, "navix-keycorridor-s6r3": 1080}
    assert {n: default_episode_length(n) for n in lengths} == lengths


def test_task_facts(tasks):
    for (name, space), t in tasks.items():
        assert t.discrete and t.action_dim == 7
        lay = t.layout
        assert t.obs_dim == lay.height * lay.width * 3
        assert t.goal_dim == (t.obs_dim if space == "full" else 5 + max(1, len(build_task(name, 0).door_cells)))
        for s in ("easy", "hard"):
            g = t.eval_goals[s]
            assert g.shape == (1, t.goal_dim) and g.dtype == np.float32
        np.testing.assert_array_equal(t.eval_goals["easy"], t.eval_goals["hard"])
        assert t.episode_length == default_episode_length(name)
    assert envs.make("navix-empty", episode_length=17).episode_length == 17


# ------------------------------------------------------------------ observation and goal maps
def test_doorkey_reset_hand_checked(tasks):
    t, tf = tasks["navix-doorkey", "substate"], tasks["navix-doorkey", "full"]
    s = t.reset(jax.random.PRNGKey(3))
    assert s.obs.dtype == jnp.float32 and s.obs.shape == (192,)
    assert float(s.obs.min()) >= 0.0 and float(s.obs.max()) <= 1.0
    assert _player(s) == ((1, 1), 0, -1)
    sym = _sym(s.obs, t)
    assert tuple(sym[1, 1]) == (TAG_PLAYER, 0, 0)              # player, facing east
    assert tuple(sym[3, 1]) == (TAG_KEY, 4, 0)                 # yellow key
    assert tuple(sym[3, 3]) == (TAG_DOOR, 4, 2)                # yellow door, locked
    assert tuple(sym[6, 6]) == (TAG_GOAL, 1, 0)                # green goal
    assert (sym[1:7, 3, 0] == TAG_WALL).sum() == 5             # the dividing wall, minus the door
    assert (sym[0, :, 0] == TAG_WALL).all() and (sym[:, 7, 0] == TAG_WALL).all()
    np.testing.assert_array_equal(np.asarray(t.goal_of(s.obs)), [1, 1, 1, 0, 0, 0])
    np.testing.assert_array_equal(np.asarray(tf.goal_of(s.obs)), np.asarray(s.obs))
    np.testing.assert_array_equal(np.asarray(tf.goal_xy(s.obs)), [1, 1])
    assert t.layout.to_text() == ("########\n#RG#GGG#\n#GG#GGG#\n#GGGGGG#\n"
                                  "#GG#GGG#\n#GG#GGG#\n#GG#GGG#\n########\n")
    np.testing.assert_array_equal(t.start_xy, [1, 1])
    np.testing.assert_array_equal(t.eval_goals["easy"][0], [6, 6, 0, 1, 0, 1])   # on goal, key, door open
    goal = jnp.asarray(t.eval_goals["easy"][0])
    assert float(t.distance(s.obs, goal)) == 10.0 and not bool(t.success(s.obs, goal))
    gf = jnp.asarray(tf.eval_goals["easy"][0])
    assert float(tf.distance(s.obs, gf)) == 10.0 and not bool(tf.success(s.obs, gf))
    np.testing.assert_array_equal(np.asarray(t.xy_to_goal(jnp.asarray([2.0, 5.0]))), [2, 5, 1, 0, 0, 0])


def test_keycorridor_reset_hand_checked(tasks):
    t = tasks["navix-keycorridor-s3r2", "substate"]
    s = t.reset(jax.random.PRNGKey(0))
    assert _player(s) == ((1, 3), 3, -1)                          # in the corridor, facing north
    sym = _sym(s.obs, t)
    chars = {1: ".", 2: "#", 4: "D", 5: "K", 6: "B", 8: "G", 10: "P"}
    assert "".join(chars[c] for c in sym[..., 0].ravel()) == (
        "#######" "#.DPDB#" "#D#.###" "#KD.D.#" "#######")
    assert tuple(sym[1, 4]) == (TAG_DOOR, 2, 2)                # the ball room's door: locked
    assert sym[1, 2, 2] == 1 and sym[3, 2, 2] == 1                # other doors: closed
    assert build_task("navix-keycorridor-s3r2", 0).door_cells == ((1, 2), (1, 4), (2, 1), (3, 2), (3, 4))
    np.testing.assert_array_equal(np.asarray(t.goal_of(s.obs)), [1, 3, 1, 0, 0, 0, 0, 0, 0, 0])
    # eval goal: ball held in the ball room's doorway, doors opened on the scripted way
    np.testing.assert_array_equal(t.eval_goals["easy"][0], [1, 4, 0, 0, 1, 1, 1, 1, 0, 0])


@pytest.mark.parametrize("name", MAIN_TASKS)
def test_reset_matches_navix_state(tasks, name):
    t = tasks[name, "substate"]
    s = t.reset(jax.random.PRNGKey(1))
    (r, c), d, pocket = _player(s)
    g = np.asarray(t.goal_of(s.obs))
    np.testing.assert_array_equal(g[:2], [r, c])
    np.testing.assert_array_equal(g[2:5], [1, 0, 0])              # nothing held
    assert (g[5:] == 0).all()                                     # every door closed (or no door)
    np.testing.assert_array_equal(t.start_xy, [r, c])
    assert t.layout.start == (r, c)
    sym = _sym(s.obs, t)
    assert tuple(sym[r, c]) == (TAG_PLAYER, 0, d)
    lay = t.layout
    walls = np.array([[ch == "#" for ch in row] for row in lay.grid])
    np.testing.assert_array_equal(walls, sym[..., 0] == TAG_WALL)


# ------------------------------------------------------------------ scripted solutions
@pytest.mark.parametrize("name,actions", [
    ("navix-empty", EMPTY_SOLUTION),
    ("navix-doorkey", DOORKEY_SOLUTION),
    ("navix-keycorridor-s3r2", KC32_SOLUTION),
    ("navix-fourrooms", FOURROOMS_SOLUTION),
    ("navix-keycorridor-s3r3", KC33_SOLUTION),
])
def test_scripted_solution_reaches_eval_goal(tasks, name, actions):
    """A hand-written solution (not the planner's, whose end state defines the evaluation goal) first
    reaches the evaluation goal at its last action, where Navix's own state says the task is solved:
    on the goal tile Navix placed, or with the ball in the player's pocket."""
    obs, term, _ = replay(name, actions)
    t = tasks[name, "substate"]
    end = np.asarray(t.goal_of(jnp.asarray(obs[-1])))
    navix_goal = np.asarray(t.reset(jax.random.PRNGKey(0)).timestep.state.entities["goal"].position).reshape(-1)
    if name.startswith("navix-keycorridor"):
        np.testing.assert_array_equal(end[2:5], [0, 0, 1])     # the ball (Navix's "goal" entity) held
        assert abs(end[:2] - navix_goal).sum() == 1             # from the cell beside it
    else:
        np.testing.assert_array_equal(end[:2], navix_goal)     # on Navix's goal tile
    for space in ("substate", "full"):
        t = tasks[name, space]
        goal = jnp.asarray(t.eval_goals["easy"][0])
        succ = np.asarray(_vsuccess(t)(jnp.asarray(obs), goal))
        assert succ[-1] and not succ[:-1].any(), (space, succ)
        dist = np.asarray(jax.jit(jax.vmap(t.distance, (0, None)))(jnp.asarray(obs), goal))
        if not name.startswith("navix-keycorridor"):
            assert dist[-1] == 0
    assert not term.any()


def test_locked_door_needs_key_and_drop_works(tasks):
    t = tasks["navix-doorkey", "substate"]
    # unlock attempt without the key, from (3, 2) facing east: the door stays locked and blocks
    obs, _, _ = replay("navix-doorkey", [R, F, L, F, R, F, L, TOGGLE, F])
    assert _sym(obs[-1], t)[3, 3, 2] == 2
    np.testing.assert_array_equal(np.asarray(t.goal_of(jnp.asarray(obs[-1])))[:2], [3, 2])
    # pick the key up, drop it on (2, 2), pick it up again
    obs, _, _ = replay("navix-doorkey", [R, F, PICK, L, DROP, PICK])
    carried = np.asarray(jax.jit(jax.vmap(t.goal_of))(jnp.asarray(obs[2:])))[:, 2:5].tolist()
    assert carried == [[0, 1, 0], [0, 1, 0], [1, 0, 0], [0, 1, 0]]
    assert _sym(obs[4], t)[2, 2, 0] == TAG_KEY
    # KeyCorridor: the ball room's door does not open without the key, nor can it be walked through
    tk = tasks["navix-keycorridor-s3r2", "substate"]
    obs, _, _ = replay("navix-keycorridor-s3r2", [R, TOGGLE, F, F])
    np.testing.assert_array_equal(np.asarray(tk.goal_of(jnp.asarray(obs[-1]))), [1, 3, 1, 0, 0, 0, 0, 0, 0, 0])
    # the ball cannot be picked up with the key in hand
    obs, _, _ = replay("navix-keycorridor-s3r2", KC32_SOLUTION[:17] + [PICK])
    np.testing.assert_array_equal(np.asarray(tk.goal_of(jnp.asarray(obs[-1])))[2:5], [0, 1, 0])


# ------------------------------------------------------------------ no termination
@pytest.mark.parametrize("name,actions", [("navix-doorkey", DOORKEY_SOLUTION),
                                          ("navix-keycorridor-s3r2", KC32_SOLUTION)])
def test_reaching_the_goal_does_not_end_or_reset(tasks, name, actions):
    extra = [DONE] * 5 + [L, L, F, F, F]                         # linger, then turn north and walk
    obs, term, steps = replay(name, actions + extra)
    assert not term.any()
    np.testing.assert_array_equal(steps, np.arange(1, len(obs) + 1))   # Navix's counter never reset
    t = tasks[name, "substate"]
    goal = jnp.asarray(t.eval_goals["easy"][0])
    succ = np.asarray(_vsuccess(t)(jnp.asarray(obs), goal))
    n = len(actions)
    assert succ[n - 1:n + 5].all()                                # stays solved while lingering
    last = np.asarray(t.goal_of(jnp.asarray(obs[-1])))
    start = np.asarray(t.goal_of(t.reset(jax.random.PRNGKey(0)).obs))
    assert not np.array_equal(last[:2], start[:2])                # not sent back to the start
    if name == "navix-doorkey":
        np.testing.assert_array_equal(last[:2], [3, 6])           # walked north from the goal
        assert not succ[-1]
    else:                                                         # the dropped key blocks the way back
        np.testing.assert_array_equal(last[:2], [1, 4])
        assert succ[-1] and last[4] == 1                          # still holding the ball


# ------------------------------------------------------------------ jit and vmap
def test_jit_vmap_and_trainer_style_rollout(tasks):
    t = tasks["navix-keycorridor-s3r2", "substate"]
    n = 3
    reset = jax.jit(jax.vmap(t.reset))
    s = reset(jax.random.split(jax.random.PRNGKey(0), n))
    assert s.obs.shape == (n, t.obs_dim)
    seq = jnp.asarray(KC32_SOLUTION, jnp.int32)
    acts = jnp.stack([seq, jnp.full_like(seq, DONE), seq])       # env 1 idles

    def rollout(s, acts):
        """Like the trainer: vmapped step, then a masked reset of 'done' envs."""
        def body(s, a_t):
            a, t_idx = a_t
            nxt, term = jax.vmap(t.step)(s, a)
            done = term | (t_idx == 10) & (jnp.arange(n) == 2)  # env 2 is reset once mid-way
            fresh = jax.vmap(t.reset)(jax.random.split(jax.random.PRNGKey(1), n))
            s2 = jax.tree.map(lambda x, y: jnp.where(done.reshape((-1,) + (1,) * (x.ndim - 1)), x, y), fresh, nxt)
            return s2, (jax.vmap(t.goal_of)(s2.obs), term)
        return jax.lax.scan(body, s, (acts.T, jnp.arange(acts.shape[1])))

    s_end, (goals, term) = jax.jit(rollout)(s, acts)
    assert not bool(term.any())
    goal = jnp.asarray(t.eval_goals["easy"][0])
    succ = jax.vmap(t.success, (0, None))(s_end.obs, goal)
    assert succ.tolist() == [True, False, False]
    np.testing.assert_array_equal(np.asarray(goals[-1, 1, :2]), [1, 3])         # idle env stayed put
    ref, _, _ = replay("navix-keycorridor-s3r2", KC32_SOLUTION)
    np.testing.assert_array_equal(np.asarray(s_end.obs[0]), ref[-1])          # jit+vmap == replay
    # single-env jit of step and of the goal functions
    s1, term1 = jax.jit(t.step)(t.reset(jax.random.PRNGKey(0)), jnp.int32(R))
    assert not bool(term1) and _player(s1)[1] == 0
    assert jax.jit(jax.vmap(t.distance, (0, None)))(s_end.obs, goal).shape == (n,)


def test_onehot_features_of_the_empty_start(tasks):
    """The networks' one-hot view: 21 units a cell, exactly one per channel; the start cell (1, 1)
    holds the player (tag 10) facing east (state 0); (0, 0) is a grey wall (tag 2, colour 5)."""
    task = envs.make("navix-empty", "substate", navix_obs="onehot")
    obs = task.reset(jax.random.PRNGKey(0)).obs
    f = np.asarray(task.obs_features(obs)).reshape(8, 8, 21)
    assert f.shape == (8, 8, 21) and np.all(f.sum(-1) == 3)
    tag, colour, state = f[..., :11], f[..., 11:17], f[..., 17:]
    assert tag[1, 1, 10] == 1 and state[1, 1, 0] == 1
    assert tag[0, 0, 2] == 1 and colour[0, 0, 5] == 1
    assert tag[3, 3, 1] == 1                                   # floor
    after = task.step(task.step(task.reset(jax.random.PRNGKey(0)), jnp.asarray(R))[0], jnp.asarray(R))[0]
    assert np.asarray(task.obs_features(after.obs)).reshape(8, 8, 21)[1, 1, 17 + 2] == 1   # facing west
    assert tasks["navix-empty", "full"].goal_features is not None
    assert task.goal_features is None                          # substate goals go in as they are
    scaled = envs.make("navix-empty", "substate", navix_obs="scaled")
    assert scaled.obs_features is None


def test_player_features_hand_checked():
    """``--navix-obs onehot+player``: the grid's one-hot view followed by the player's row, column
    and direction one-hot, decoded from the grid. Empty 8x8 starts at (1, 1) facing east; after
    F, F, R the player is at (1, 3) facing south."""
    task = envs.make("navix-empty", "substate", navix_obs="onehot+player")
    s = task.reset(jax.random.PRNGKey(0))
    f = np.asarray(task.obs_features(s.obs))
    assert f.shape == (8 * 8 * 21 + 8 + 8 + 4,)
    np.testing.assert_array_equal(f[:8 * 8 * 21], np.asarray(onehot_features(s.obs, 8, 8)))
    assert list(np.nonzero(f[8 * 8 * 21:])[0]) == [1, 8 + 1, 16 + 0]
    for a in (F, F, R):
        s = task.step(s, jnp.asarray(a))[0]
    assert list(np.nonzero(np.asarray(task.obs_features(s.obs))[8 * 8 * 21:])[0]) == [1, 8 + 3, 16 + 1]


def test_q_all_matches_one_encode_sa_call_per_action(tasks):
    """Learner.q_all (what --eval-policy critic takes the argmax of) gives every action's f(s, a, g)
    at once: the same values as one encode_sa call per action."""
    from ucgr.crl.learner import Learner
    from ucgr.crl.networks import paired_energy

    t = tasks["navix-empty", "substate"]
    learner = Learner(Config(env="navix-empty", eval_policy="critic"), t)
    state = learner.init(jax.random.PRNGKey(0))
    obs = jax.vmap(t.reset)(jax.random.split(jax.random.PRNGKey(1), 3)).obs
    goal = jnp.repeat(jnp.asarray(t.eval_goals["easy"][:1]), 3, 0)
    q = np.asarray(learner.q_all(state.critic, obs, goal))
    assert q.shape == (3, t.action_dim)
    g_repr = learner.encode_g(state.critic, goal)
    for a in range(t.action_dim):
        sa = learner.encode_sa(state.critic, obs, jnp.full((3,), a))
        np.testing.assert_allclose(q[:, a], np.asarray(paired_energy(sa, g_repr, learner.cfg.energy)), rtol=1e-5)


def test_trainer_evaluates_the_critic_policy(tasks, monkeypatch):
    """A trainer with eval_policy=critic acts by argmax_a of Learner.q_all. With q_all made to
    prefer "forward", the evaluation walks east from the 5x5 start to the wall, two cells from the
    goal; the untrained actor's greedy evaluation of the same carry stays at the start, four cells
    away."""
    from ucgr.training.trainer import make_train

    cfg = Config(env="navix-empty-5x5", method="crl", num_envs=4, unroll_length=8,
                 updates_per_round=2, batch_size=16, hidden=16, repr_dim=8, prefill_steps=64,
                 buffer_size=1024, num_evals=1, eval_episodes=2, steps=64 + 2 * 32)
    by_actor = make_train(cfg.replace(eval_policy="greedy"))
    carry = jax.jit(by_actor.init)(jax.random.PRNGKey(0))
    by_critic = make_train(cfg.replace(eval_policy="critic"))
    monkeypatch.setattr(by_critic.learner, "q_all",
                        lambda critic, obs, goal: jnp.broadcast_to(jax.nn.one_hot(F, 7), (obs.shape[0], 7)))
    metrics = {name: jax.jit(tr.evaluate)(carry)[1] for name, tr in (("actor", by_actor), ("critic", by_critic),
                                                                       ("default", make_train(cfg)))}
    dist = {name: float(m["easy/distance"]) for name, m in metrics.items()}
    assert dist["actor"] == pytest.approx(4.0)
    n = by_critic.task.episode_length
    assert dist["critic"] == pytest.approx((3 + 2 * (n - 1)) / n, rel=1e-5)   # 3 after one step, then 2
    # Beside a non-greedy evaluation, the greedy figures of the same parameters; greedy alone has none.
    assert float(metrics["critic"]["easy/distance_greedy"]) == pytest.approx(4.0)
    assert "easy/success_greedy" not in metrics["actor"]
    # The discrete default samples from the policy (the paper's proportion over parallel agents): the
    # untrained policy's samples leave the start, where its greedy action does not.
    assert make_train(cfg).cfg.eval_policy == "sample"
    assert float(metrics["default"]["easy/distance_greedy"]) == pytest.approx(4.0)
    assert dist["default"] != pytest.approx(4.0)


def test_compact_features_code_what_changes_along_the_doorkey_solution():
    """--navix-obs compact: along DoorKey's scripted solution, the player's one-hot cell is its
    decoded cell, the key's one-hot cell is where the key lies until it is picked up and zeros after,
    and the door's state goes locked -> open when toggled. 42 units instead of the grid's 1,344."""
    t = envs.make("navix-doorkey", "substate", navix_obs="compact", navix_layouts=FIXED)
    H, W = t.layout.height, t.layout.width
    obs = np.asarray(replay("navix-doorkey", DOORKEY_SOLUTION)[0])
    f = np.asarray(jax.jit(t.obs_features)(obs))
    assert f.shape == (len(DOORKEY_SOLUTION), H + W + 4 + 3 + H + W + 3)
    sub = np.asarray(jax.jit(t.goal_of)(obs))
    np.testing.assert_array_equal(f[:, :H].argmax(1), sub[:, 0])
    np.testing.assert_array_equal(f[:, H:H + W].argmax(1), sub[:, 1])
    np.testing.assert_array_equal(f[:, H + W + 4:H + W + 7], sub[:, 2:5])   # holds nothing / key / ball
    key = f[:, H + W + 7:H + W + 7 + H + W]
    picked = DOORKEY_SOLUTION.index(PICK)
    assert key[:picked].sum(1).tolist() == [2.0] * picked and key[picked:].sum() == 0
    door = f[:, -3:].argmax(1)            # 0 open, 1 closed, 2 locked
    toggled = DOORKEY_SOLUTION.index(TOGGLE)
    assert set(door[:toggled]) == {2} and set(door[toggled:]) == {0}


def test_navix_goal_without_doors_keeps_cell_and_held_and_success_along_the_solution():
    """--navix-goal cell+held drops the door flags: a 5-number goal whose success is unchanged."""
    from ucgr.config import validate

    name = "navix-keycorridor-s3r3"
    with_doors = envs.make(name, navix_layouts=FIXED)
    without = envs.make(name, navix_goal="cell+held", navix_layouts=FIXED)
    assert with_doors.goal_dim == 5 + len(build_task(name, 0).door_cells) and without.goal_dim == 5
    np.testing.assert_array_equal(without.eval_goals["easy"], with_doors.eval_goals["easy"][:, :5])
    obs, _, _ = replay(name, solution(name))    # every observation of the scripted solution
    full_goals = jax.vmap(with_doors.goal_of)(obs)
    np.testing.assert_array_equal(np.asarray(jax.vmap(without.goal_of)(obs)), np.asarray(full_goals[:, :5]))
    ok_with = jax.vmap(with_doors.success, (0, None))(obs, jnp.asarray(with_doors.eval_goals["easy"][0]))
    ok_without = jax.vmap(without.success, (0, None))(obs, jnp.asarray(without.eval_goals["easy"][0]))
    np.testing.assert_array_equal(np.asarray(ok_with), np.asarray(ok_without))
    assert bool(ok_without[-1]) and not bool(ok_without[0])
    for bad in (Config(env="pointmaze-u", navix_goal="cell+held"),
                Config(env="navix-doorkey", goal="full", navix_goal="cell+held"),
                Config(env="pointmaze-u", navix_goal_input="onehot")):
        with pytest.raises(ConfigError, match="only for Navix sub-state goals"):
            validate(bad)


def test_navix_goal_input_codes_the_cell_one_hot_and_raw_leaves_the_goal_as_it_is():
    """--navix-goal-input: what the networks see of a substate goal (success and the goal itself unchanged)."""
    name = "navix-keycorridor-s3r3"
    onehot = envs.make(name, navix_goal_input="onehot", navix_layouts=FIXED)
    raw = envs.make(name, navix_layouts=FIXED)
    assert raw.goal_features is None
    obs, _, _ = replay(name, solution(name))
    goals = jax.vmap(onehot.goal_of)(obs)
    np.testing.assert_array_equal(np.asarray(goals), np.asarray(jax.vmap(raw.goal_of)(obs)))
    coded = np.asarray(onehot.goal_features(goals))
    H, W = onehot.layout.height, onehot.layout.width
    assert coded.shape == (len(obs), H + W + onehot.goal_dim - 2)
    rows, cols = coded[:, :H].argmax(1), coded[:, H:H + W].argmax(1)
    np.testing.assert_array_equal(np.stack([rows, cols], 1), np.asarray(goals[:, :2]).astype(int))
    assert (coded[:, :H].sum(1) == 1).all() and (coded[:, H:H + W].sum(1) == 1).all()
    np.testing.assert_array_equal(coded[:, H + W:], np.asarray(goals[:, 2:]))
    both = np.asarray(envs.make(name, navix_goal_input="onehot+raw", navix_layouts=FIXED).goal_features(goals))
    np.testing.assert_array_equal(both, np.concatenate([coded, np.asarray(goals[:, :2])], 1))
    # the learner feeds the coded goal to the networks
    from ucgr.training.trainer import make_train
    tr = make_train(Config(env=name, navix_goal_input="onehot", navix_layouts=FIXED))
    assert tr.learner.goal_in(jnp.asarray(goals)).shape == coded.shape

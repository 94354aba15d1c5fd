"""The CRL objectives against values computed by hand (numpy, written out term by term)."""

import math

import jax.numpy as jnp
import numpy as np
import pytest

from ucgr.crl import losses
from ucgr.crl.networks import energy, gaussian_sample, paired_energy

L = np.array([[2.0, 0.0, -1.0],
              [0.5, 1.0, 0.0],
              [0.0, 3.0, 1.0]], np.float32)


def test_infonce_by_hand():
    # Row i: -log softmax(L[i])[i]; rows: 2 - lse(2,0,-1), 1 - lse(.5,1,0), 1 - lse(0,3,1)
    lse = [math.log(sum(math.exp(v) for v in row)) for row in L]
    nce = np.mean([lse[i] - L[i, i] for i in range(3)])
    reg = 0.1 * np.mean([v ** 2 for v in lse])
    loss, aux = losses.infonce_loss(jnp.asarray(L), 0.1)
    assert float(aux["critic_nce"]) == pytest.approx(nce, rel=1e-6)
    assert float(aux["critic_reg"]) == pytest.approx(reg, rel=1e-6)
    assert float(loss) == pytest.approx(nce + reg, rel=1e-6)
    # the column logsumexps are UCGR's scores of the positives
    col = [math.log(sum(math.exp(L[i, j]) for i in range(3))) for j in range(3)]
    np.testing.assert_allclose(aux["column_lse"], col, rtol=1e-6)
    assert float(aux["accuracy"]) == pytest.approx(2 / 3)  # row 2 prefers column 1


def test_symmetric_infonce_by_hand():
    # the mean of the row-wise loss and the column-wise one: column j: lse(L[:, j]) - L[j, j]
    row = [math.log(sum(math.exp(v) for v in L[i])) - L[i, i] for i in range(3)]
    col = [math.log(sum(math.exp(L[i, j]) for i in range(3))) - L[j, j] for j in range(3)]
    loss, aux = losses.infonce_loss(jnp.asarray(L), 0.0, "symmetric")
    assert float(aux["critic_nce"]) == pytest.approx(0.5 * (np.mean(row) + np.mean(col)), rel=1e-6)
    assert float(loss) == pytest.approx(float(aux["critic_nce"]), rel=1e-6)
    # a constant added to one row (a term c(s, a)) leaves the forward loss alone, not the symmetric
    shifted = jnp.asarray(L).at[0].add(2.0)
    assert float(losses.infonce_loss(shifted, 0.0)[0]) == pytest.approx(np.mean(row), rel=1e-6)
    assert float(losses.infonce_loss(shifted, 0.0, "symmetric")[0]) != pytest.approx(float(loss), rel=1e-3)


def test_energies_by_hand():
    sa = jnp.array([[1.0, 0.0], [0.0, 2.0]])
    g = jnp.array([[1.0, 1.0], [3.0, 0.0], [0.0, 0.0]])
    np.testing.assert_allclose(energy(sa, g, "dot"), [[1, 3, 0], [2, 0, 0]], atol=1e-6)
    l2 = -np.array([[1.0, 2.0, 1.0], [math.sqrt(2), math.sqrt(13), 2.0]])
    np.testing.assert_allclose(energy(sa, g, "l2"), l2, rtol=1e-5)
    np.testing.assert_allclose(paired_energy(sa, g[:2], "l2"), np.diag(l2[:, :2]), rtol=1e-5)
    np.testing.assert_allclose(paired_energy(sa, g[:2], "dot"), [1.0, 0.0], atol=1e-6)


def test_discrete_actor_loss_and_entropy_by_hand():
    q = jnp.array([[1.0, 0.0, -1.0], [0.0, 2.0, 0.0]])
    logits = jnp.array([[0.0, 0.0, 0.0], [math.log(2.0), 0.0, 0.0]])  # probs 1/3 each; 1/2,1/4,1/4
    alpha = 0.5
    loss, ent = losses.discrete_actor_loss(q, logits, alpha)
    h0, h1 = math.log(3), -(0.5 * math.log(0.5) + 2 * 0.25 * math.log(0.25))
    e0, e1 = (1 + 0 - 1) / 3, 0.5 * 0 + 0.25 * 2 + 0.25 * 0
    expected = np.mean([-e0 - alpha * h0, -e1 - alpha * h1])
    np.testing.assert_allclose(ent, [h0, h1], rtol=1e-6)
    assert float(loss) == pytest.approx(expected, rel=1e-6)


def test_continuous_actor_and_alpha_losses():
    q = jnp.array([1.0, 3.0])
    logp = jnp.array([-1.0, 0.5])
    assert float(losses.continuous_actor_loss(q, logp, 0.2)) == pytest.approx(np.mean([0.2 * -1 - 1, 0.2 * 0.5 - 3]))
    # entropy (-logp) = [1, -0.5], target -2 -> entropy above target -> the loss grows with alpha
    val = losses.alpha_loss(jnp.log(0.2), -logp, -2.0)
    assert float(val) == pytest.approx(0.2 * np.mean([1 + 2, -0.5 + 2]), rel=1e-6)


def test_tanh_gaussian_log_prob_matches_density():
    """The tanh-corrected log-prob equals a numerical change of variables."""
    import jax

    mean, log_std = jnp.array([[0.3]]), jnp.array([[-0.5]])
    a, logp = gaussian_sample(mean, log_std, jax.random.PRNGKey(3))
    u = np.arctanh(float(a[0, 0]))
    std = math.exp(-0.5)
    dens_u = math.exp(-0.5 * ((u - 0.3) / std) ** 2) / (std * math.sqrt(2 * math.pi))
    expected = math.log(dens_u / (1 - math.tanh(u) ** 2))
    assert float(logp[0]) == pytest.approx(expected, rel=1e-4)


@pytest.mark.parametrize("sa_encoder", ["concat", "heads"])
def test_all_actions_encoder_matches_one_hot_calls(sa_encoder):
    """phi(s, .) of every action at once (the discrete actor's exact expectation) equals A calls
    of phi(s, one_hot(a)): the split first layer is the Dense layer on [s, a], and a one-hot picks
    its action's head."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    from ucgr.crl.networks import Critic

    net = Critic((16, 16), 8, obs_dim=5, action_dim=3, sa_encoder=sa_encoder)
    obs = jax.random.normal(jax.random.PRNGKey(1), (4, 5))
    params = net.init(jax.random.PRNGKey(0), obs, jnp.zeros((4, 3)), jnp.zeros((4, 2)))
    every = net.apply(params, obs, method=Critic.encode_sa_all)
    for a in range(3):
        one = net.apply(params, obs, jax.nn.one_hot(jnp.full((4,), a), 3), method=Critic.encode_sa)
        np.testing.assert_allclose(np.asarray(every[:, a]), np.asarray(one), rtol=1e-5, atol=1e-6)
    # and the actions differ: each one's representation depends on the state through its own weights
    assert float(jnp.abs(every[:, 0] - every[:, 1]).max()) > 1e-3


def test_actor_goals_mix_in_other_rows_goals():
    """actor_random_goals = 0.5 gives the first half of the rows the previous row's positive and
    leaves the rest alone; a continuous task's default keeps every row's own future."""
    import jax.numpy as jnp
    import numpy as np

    from ucgr.config import Config
    from ucgr.crl.learner import Learner
    from ucgr.envs import make

    task = make("pointmaze-u")
    g = jnp.arange(8.0)[:, None] * jnp.ones((8, 2))
    mixed = Learner(Config(actor_random_goals=0.5), task).actor_goals(g)
    np.testing.assert_array_equal(np.asarray(mixed[:, 0]), [7, 0, 1, 2, 4, 5, 6, 7])
    np.testing.assert_array_equal(np.asarray(Learner(Config(), task).actor_goals(g)), np.asarray(g))


def test_discrete_actor_target_loss_by_hand_and_alive_when_deterministic():
    """The cross-entropy to softmax(f/alpha): value by hand, the same minimiser as the expected
    objective, and a gradient that stays when the policy is one-hot on the wrong action."""
    import jax

    q = jnp.array([[1.0, 0.0, -1.0]])
    alpha = 0.5
    logits = jnp.zeros((1, 3))
    t = np.exp(np.array([1.0, 0.0, -1.0]) / alpha)
    t /= t.sum()
    loss, _ = losses.discrete_actor_loss(q, logits, alpha, "target")
    assert float(loss) == pytest.approx(-np.sum(t * np.log(1 / 3)), rel=1e-6)
    # both objectives are minimised at logits = f / alpha (up to a constant): zero gradient there
    for kind in ("expected", "target"):
        g = jax.grad(lambda z: losses.discrete_actor_loss(q, z, alpha, kind)[0])(q / alpha)
        np.testing.assert_allclose(np.asarray(g), 0.0, atol=1e-6)
    # a saturated policy on the worst action: the expected objective's gradient is exactly 0
    dead = jnp.array([[-200.0, -200.0, 200.0]])
    g_exp = jax.grad(lambda z: losses.discrete_actor_loss(q, z, alpha, "expected")[0])(dead)
    g_tgt = jax.grad(lambda z: losses.discrete_actor_loss(q, z, alpha, "target")[0])(dead)
    assert float(jnp.abs(g_exp).max()) == 0.0
    assert float(g_tgt[0, 0]) < -0.5 and float(g_tgt[0, 2]) > 0.5


def test_actor_logit_cap_bounds_logits_and_keeps_parameters():
    """--actor-logit-cap: logits are cap * tanh(l / cap) of the uncapped actor's (same parameter
    tree, so a seed gives the same network), never beyond +-cap, so that no action's probability
    falls below exp(-2 cap) / A however far the raw logits grow."""
    import jax

    from ucgr.crl.networks import CategoricalActor

    obs, goal = jnp.ones((4, 6)) * 50.0, jnp.ones((4, 2))
    plain, capped = CategoricalActor((8,), 3), CategoricalActor((8,), 3, logit_cap=2.0)
    params = plain.init(jax.random.PRNGKey(0), obs, goal)
    assert jax.tree.structure(params) == jax.tree.structure(capped.init(jax.random.PRNGKey(0), obs, goal))
    raw, out = plain.apply(params, obs, goal), capped.apply(params, obs, goal)
    np.testing.assert_allclose(np.asarray(out), 2.0 * np.tanh(np.asarray(raw) / 2.0), rtol=1e-6)
    assert float(jnp.abs(out).max()) <= 2.0
    # the floor on every action's probability: exp(-2 cap) / A at worst
    p = jax.nn.softmax(capped.apply(params, obs * 100.0, goal))
    assert float(p.min()) >= np.exp(-4.0) / 3 * 0.99

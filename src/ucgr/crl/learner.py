"""The CRL learner: parameters, optimiser states, one update step, and acting.

Critic, actor and temperature gradients are all taken at the same (pre-update) parameters from
one batch; the actor treats the critic as fixed. Continuous actions use a tanh-Gaussian; discrete
ones a categorical whose expectation and entropy are exact over the action set.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import optax

from ucgr.config.defaults import resolved
from ucgr.crl import losses
from ucgr.crl.buffer import Batch
from ucgr.crl.networks import CategoricalActor, Critic, GaussianActor, energy, gaussian_sample, paired_energy


class LearnerState(NamedTuple):
    critic: dict
    actor: dict
    log_alpha: jax.Array
    critic_opt: optax.OptState
    actor_opt: optax.OptState
    alpha_opt: optax.OptState


class Learner:
    """Networks and optimisers for one task and config; all methods are pure."""

    def __init__(self, cfg, task):
        cfg = resolved(cfg, task.discrete)
        hidden = (cfg.hidden,) * cfg.layers
        self.cfg, self.task = cfg, task
        self.discrete = task.discrete
        # obs_dim here is what the networks see (a task may code its observation, e.g. one-hot)
        net_obs_dim = self.obs_in(jnp.zeros((1, task.obs_dim))).shape[-1]
        self.critic_net = Critic(hidden, cfg.repr_dim, net_obs_dim, task.action_dim, cfg.layer_norm, cfg.sa_encoder)
        self.actor_net = (CategoricalActor(hidden, task.action_dim, cfg.actor_logit_cap or None) if task.discrete
                          else GaussianActor(hidden, task.action_dim))
        self.critic_tx = optax.adam(cfg.critic_lr)
        self.actor_tx = optax.adam(cfg.actor_lr)
        self.alpha_tx = optax.adam(cfg.alpha_lr)
        if cfg.target_entropy is not None:
            self.target_entropy = cfg.target_entropy
        elif task.discrete:
            # A fraction of the maximum entropy log(A), as is usual for discrete SAC.
            self.target_entropy = 0.5 * float(jnp.log(task.action_dim))
        else:
            self.target_entropy = -float(task.action_dim)

    def obs_in(self, obs):
        """What the networks see of an observation (the task's features of it, or itself)."""
        return obs if self.task.obs_features is None else self.task.obs_features(obs)

    def goal_in(self, goal):
        """What the networks see of a goal."""
        return goal if self.task.goal_features is None else self.task.goal_features(goal)

    def _action_in(self, action):
        return jax.nn.one_hot(action, self.task.action_dim) if self.discrete else action

    def init(self, key) -> LearnerState:
        kc, ka = jax.random.split(key)
        t = self.task
        obs = self.obs_in(jnp.zeros((1, t.obs_dim)))
        goal = self.goal_in(jnp.zeros((1, t.goal_dim)))
        act = jnp.zeros((1, t.action_dim))
        critic = self.critic_net.init(kc, obs, act, goal)
        actor = self.actor_net.init(ka, obs, goal)
        # alpha_init: discrete tasks start cooler than SAC's usual 1, which keeps a categorical policy
        # uniform for a long time next to its small critic gaps (docs/decisions.md).
        log_alpha = jnp.log(jnp.asarray(self.cfg.alpha_init, jnp.float32))
        return LearnerState(critic, actor, log_alpha, self.critic_tx.init(critic),
                            self.actor_tx.init(actor), self.alpha_tx.init(log_alpha))

    # --- critic -----------------------------------------------------------------------------
    def encode_sa(self, critic, obs, action):
        return self.encode_sa_raw(critic, obs, self._action_in(action))

    def encode_sa_raw(self, critic, obs, action_in):
        return self.critic_net.apply(critic, self.obs_in(obs), action_in, method=Critic.encode_sa)

    def encode_g(self, critic, goal):
        return self.critic_net.apply(critic, self.goal_in(goal), method=Critic.encode_g)

    def q_all(self, critic, obs, goal):
        """f(s, a, g) for every discrete action: (N, A) for rows of obs and goals."""
        sa_all = self.critic_net.apply(critic, self.obs_in(obs), method=Critic.encode_sa_all)
        return paired_energy(sa_all, self.encode_g(critic, goal)[:, None, :], self.cfg.energy)

    def policy_out(self, actor, obs, goal):
        """The actor network's output: logits (discrete) or (mean, log_std)."""
        return self.actor_net.apply(actor, self.obs_in(obs), self.goal_in(goal))

    @property
    def shares_forward(self) -> bool:
        """Whether the critic loss computes phi(s, a) for every action anyway (a heads encoder on a
        finite action set): the actor's loss then reuses it instead of a second forward pass."""
        return self.discrete and self.cfg.sa_encoder == "heads"

    def shared_forward(self, aux):
        """What the actor's loss reads off the critic loss's aux (see ``actor_loss``), or None."""
        return (aux["sa_all"], aux["g_repr"]) if self.shares_forward else None

    def critic_loss(self, critic, batch: Batch):
        if self.shares_forward:
            # What HeadsEncoder.__call__ computes, with every action's phi kept for the actor.
            sa_all = self.critic_net.apply(critic, self.obs_in(batch.obs), method=Critic.encode_sa_all)
            sa = jnp.einsum("...a,...ad->...d", self._action_in(batch.action), sa_all)
        else:
            sa = self.encode_sa(critic, batch.obs, batch.action)
        g = self.encode_g(critic, batch.goal)
        logits = energy(sa, g, self.cfg.energy)
        loss, aux = losses.infonce_loss(logits, self.cfg.logsumexp_coef, self.cfg.infonce)
        aux["sa_repr"] = sa
        if self.shares_forward:
            aux["sa_all"], aux["g_repr"] = sa_all, g
        return loss, aux

    # --- actor ------------------------------------------------------------------------------
    def actor_goals(self, goal):
        """The actor's goals: eq. 7 draws them independently of the states, p(s) p(g), while a
        batch's positive is its own state's future. The first ``actor_random_goals`` fraction of
        rows takes the previous row's positive (rows are independent draws, so that is a draw
        from the goal marginal), as the original CRL code's ``random_goals``. With own futures only,
        a state where the agent got stuck is trained almost only towards itself, and the actor keeps
        a no-op there that the critic already ranks last (docs/decisions.md)."""
        n = int(round(self.cfg.actor_random_goals * goal.shape[0]))
        if n == 0:
            return goal
        return goal.at[:n].set(jnp.roll(goal, 1, axis=0)[:n])

    def actor_loss(self, actor, critic, log_alpha, batch: Batch, key, shared=None):
        """``shared``: the critic loss's (sa_all, g_repr) at the same critic parameters, if it has them:
        the actor's q_all is then read off them (its goals are rows of the batch's, see actor_goals)."""
        alpha = jnp.exp(log_alpha)
        goal = self.actor_goals(batch.goal)
        if self.discrete:
            logits_pi = self.policy_out(actor, batch.obs, goal)
            if shared is None:
                q_all = self.q_all(critic, batch.obs, goal)
            else:
                sa_all, g_repr = jax.lax.stop_gradient(shared)
                q_all = paired_energy(sa_all, self.actor_goals(g_repr)[:, None, :], self.cfg.energy)
            loss, entropy = losses.discrete_actor_loss(q_all, logits_pi, alpha, self.cfg.discrete_actor)
        else:
            mean, log_std = self.policy_out(actor, batch.obs, goal)
            action, logp = gaussian_sample(mean, log_std, key)
            q = paired_energy(self.encode_sa_raw(critic, batch.obs, action), self.encode_g(critic, goal),
                              self.cfg.energy)
            loss = losses.continuous_actor_loss(q, logp, alpha)
            entropy = -logp
        return loss, entropy

    # --- one update -------------------------------------------------------------------------
    def update(self, state: LearnerState, batch: Batch, key):
        (c_loss, aux), c_grad = jax.value_and_grad(self.critic_loss, has_aux=True)(state.critic, batch)
        critic_fixed = jax.lax.stop_gradient(state.critic)
        shared = self.shared_forward(aux)
        (a_loss, entropy), a_grad = jax.value_and_grad(self.actor_loss, has_aux=True)(
            state.actor, critic_fixed, state.log_alpha, batch, key, shared)
        al_loss, al_grad = jax.value_and_grad(losses.alpha_loss)(state.log_alpha, entropy, self.target_entropy)

        c_upd, critic_opt = self.critic_tx.update(c_grad, state.critic_opt, state.critic)
        a_upd, actor_opt = self.actor_tx.update(a_grad, state.actor_opt, state.actor)
        al_upd, alpha_opt = self.alpha_tx.update(al_grad, state.alpha_opt, state.log_alpha)
        new = LearnerState(optax.apply_updates(state.critic, c_upd), optax.apply_updates(state.actor, a_upd),
                           optax.apply_updates(state.log_alpha, al_upd), critic_opt, actor_opt, alpha_opt)
        metrics = {
            "critic_loss": c_loss, "actor_loss": a_loss, "alpha_loss": al_loss,
            "alpha": jnp.exp(state.log_alpha), "entropy": jnp.mean(entropy),
            "critic_nce": aux["critic_nce"], "critic_reg": aux["critic_reg"],
            "accuracy": aux["accuracy"], "logits_pos": aux["logits_pos"], "logits_neg": aux["logits_neg"],
            "grad_norm_critic": optax.tree.norm(c_grad), "grad_norm_actor": optax.tree.norm(a_grad),
        }
        # Column logsumexps of this batch's logits: UCGR scores its positives with them.
        side = {"column_lse": aux["column_lse"], "sa_repr": aux["sa_repr"]}
        return new, metrics, side

    # --- acting -----------------------------------------------------------------------------
    def act(self, actor, obs, goal, key, deterministic: bool = False):
        out = self.policy_out(actor, obs, goal)
        if self.discrete:
            return jnp.argmax(out, -1) if deterministic else jax.random.categorical(key, out)
        mean, log_std = out
        if deterministic:
            return jnp.tanh(mean)
        return gaussian_sample(mean, log_std, key)[0]

    def random_action(self, key, n: int):
        if self.discrete:
            return jax.random.randint(key, (n,), 0, self.task.action_dim)
        return jax.random.uniform(key, (n, self.task.action_dim), minval=-1.0, maxval=1.0)

    def critic_value(self, state: LearnerState, obs, goal):
        """f(s, pi_det(s, g), g) for rows of obs and goals (MEGA's Q-cutoff, pictures)."""
        a = self.act(state.actor, obs, goal, None, deterministic=True)
        return paired_energy(self.encode_sa(state.critic, obs, a), self.encode_g(state.critic, goal), self.cfg.energy)

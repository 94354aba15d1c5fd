"""Trajectory replay buffer with future-goal sampling.

Layout: time-major ring per environment, arrays of shape (capacity_steps, num_envs, ...), written
one round (unroll_length steps of every env) at a time, first in first out. Each stored step t
holds the observation and action at t and the achieved goal of the state *after* the action,
``next_goal[t] = goal(s_{t+1})``. The positive goal of step t at offset k >= 1 is then
``next_goal[t + k - 1] = goal(s_{t+k})``: strictly in the future, and the episode's final state
(which the auto-reset never stores as an observation) is still a valid goal.

Future offsets are drawn from a truncated geometric, P(k) proportional to gamma^(k-1) for k = 1..n,
where n is the number of steps from t to the last stored step of the same episode (same env,
same episode id). That is the distribution of the L x L matrix construction in the Brax-based CRL
code, at constant cost per transition instead of quadratic in the episode length. Episode ids
increase along time within an env, so the episode's last stored step is found by binary search.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp


class Buffer(NamedTuple):
    obs: jax.Array        # (C, E, obs_dim)
    action: jax.Array     # (C, E, act_dim) float or (C, E) int32
    next_goal: jax.Array  # (C, E, goal_dim)
    ep_id: jax.Array      # (C, E) int32, non-decreasing along time within an env
    ptr: jax.Array        # () int32, next slot to write
    count: jax.Array      # () int32, filled slots (<= C)
    # Where set, obs (next_goal) * levels is a whole number in 0..255 for every stored value (Navix's
    # symbolic grid): the buffer holds it as uint8, a quarter of float32, and hands back exactly the
    # float32 it was given (x / levels recomputed as the task computed it).
    obs_levels: Any = None    # (obs_dim,) float32 or None
    goal_levels: Any = None   # (goal_dim,) float32 or None


class Batch(NamedTuple):
    obs: jax.Array
    action: jax.Array
    goal: jax.Array       # positive (future) goal of each transition


def capacity_steps(buffer_size: int, num_envs: int, unroll_length: int) -> int:
    """Time slots per env: a whole number of rounds so a round never wraps inside itself."""
    rounds = max(2, buffer_size // (num_envs * unroll_length))
    return rounds * unroll_length


def init(cap: int, num_envs: int, obs_dim: int, goal_dim: int, action_dim: int, discrete: bool,
         obs_levels=None, goal_levels=None) -> Buffer:
    act = (jnp.zeros((cap, num_envs), jnp.int32) if discrete
           else jnp.zeros((cap, num_envs, action_dim), jnp.float32))
    store = lambda levels: jnp.float32 if levels is None else jnp.uint8
    as_levels = lambda levels: None if levels is None else jnp.asarray(levels, jnp.float32)
    return Buffer(
        obs=jnp.zeros((cap, num_envs, obs_dim), store(obs_levels)),
        action=act,
        next_goal=jnp.zeros((cap, num_envs, goal_dim), store(goal_levels)),
        ep_id=jnp.zeros((cap, num_envs), jnp.int32),
        ptr=jnp.zeros((), jnp.int32),
        count=jnp.zeros((), jnp.int32),
        obs_levels=as_levels(obs_levels),
        goal_levels=as_levels(goal_levels),
    )


def _encode(x, levels):
    return x if levels is None else jnp.round(x * levels)


def _decode(x, levels):
    return x if levels is None else x.astype(jnp.float32) / levels


def insert(buf: Buffer, obs, action, next_goal, ep_id) -> Buffer:
    """Write one round: arrays of shape (U, E, ...). The capacity is a multiple of U."""
    u = obs.shape[0]
    cap = buf.obs.shape[0]
    at = lambda a, x: jax.lax.dynamic_update_slice_in_dim(a, x.astype(a.dtype), buf.ptr, axis=0)
    return buf._replace(
        obs=at(buf.obs, _encode(obs, buf.obs_levels)),
        action=at(buf.action, action),
        next_goal=at(buf.next_goal, _encode(next_goal, buf.goal_levels)),
        ep_id=at(buf.ep_id, ep_id),
        ptr=(buf.ptr + u) % cap,
        count=jnp.minimum(buf.count + u, cap),
    )


def _physical(buf: Buffer, logical):
    cap = buf.obs.shape[0]
    return (buf.ptr - buf.count + logical) % cap


def truncated_geometric(key, gamma, n):
    """k in 1..n with P(k) proportional to gamma^(k-1), by inverting the CDF. n >= 1 (array)."""
    u = jax.random.uniform(key, jnp.shape(n))
    frac = 1.0 - u * (1.0 - gamma ** n.astype(jnp.float32))
    k = jnp.ceil(jnp.log(frac) / jnp.log(gamma))
    return jnp.clip(k, 1, n).astype(jnp.int32)


def episode_last(buf: Buffer, env, logical):
    """Logical index of the last stored step of the episode holding (logical, env)."""
    cap = buf.obs.shape[0]
    target = buf.ep_id[_physical(buf, logical), env]
    lo, hi = logical, jnp.broadcast_to(buf.count - 1, jnp.shape(logical))

    def body(_, lohi):
        lo, hi = lohi
        mid = (lo + hi + 1) // 2
        same = buf.ep_id[_physical(buf, mid), env] == target
        return jnp.where(same, mid, lo), jnp.where(same, hi, mid - 1)

    iters = max(1, int(cap).bit_length())
    lo, _ = jax.lax.fori_loop(0, iters, body, (lo, hi))
    return lo


def sample(buf: Buffer, key, batch_size: int, gamma: float) -> Batch:
    """Uniform transitions with hindsight future goals from the same episode of the same env."""
    k_env, k_t, k_off = jax.random.split(key, 3)
    num_envs = buf.obs.shape[1]
    env = jax.random.randint(k_env, (batch_size,), 0, num_envs)
    t = jax.random.randint(k_t, (batch_size,), 0, buf.count)
    n = episode_last(buf, env, t) - t + 1
    k = truncated_geometric(k_off, gamma, n)
    p = _physical(buf, t)
    pg = _physical(buf, t + k - 1)
    return Batch(obs=_decode(buf.obs[p, env], buf.obs_levels), action=buf.action[p, env],
                 goal=_decode(buf.next_goal[pg, env], buf.goal_levels))


def sample_final(buf: Buffer, key, n: int) -> Batch:
    """n uniform transitions, each with the last stored achieved goal of its own episode (JaxGCRL's
    UCGR candidates: the final states of the sampled pairs' trajectories)."""
    p_t, env = _uniform_logical(buf, key, n)
    p, pg = _physical(buf, p_t), _physical(buf, episode_last(buf, env, p_t))
    return Batch(obs=_decode(buf.obs[p, env], buf.obs_levels), action=buf.action[p, env],
                 goal=_decode(buf.next_goal[pg, env], buf.goal_levels))


def _uniform_logical(buf: Buffer, key, n: int):
    k_env, k_t = jax.random.split(key)
    env = jax.random.randint(k_env, (n,), 0, buf.obs.shape[1])
    return jax.random.randint(k_t, (n,), 0, buf.count), env


def _uniform(buf: Buffer, key, n: int):
    t, env = _uniform_logical(buf, key, n)
    return _physical(buf, t), env


def sample_goals(buf: Buffer, key, n: int):
    """n achieved goals drawn uniformly from the buffer (with replacement)."""
    p, env = _uniform(buf, key, n)
    return _decode(buf.next_goal[p, env], buf.goal_levels)


def sample_obs(buf: Buffer, key, n: int):
    """n stored observations drawn uniformly from the buffer (with replacement)."""
    p, env = _uniform(buf, key, n)
    return _decode(buf.obs[p, env], buf.obs_levels)

"""The paper's three metrics over parallel evaluation episodes (DESIGN.md, "Metrics"), the keys that
keep evaluation layouts apart from training ones, and the record of when each evaluation goal was
first achieved in training."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np


def episode_metrics(success, distance):
    """success, distance: (T, N) per step (after each action) and episode.

    success rate: fraction of episodes at the goal at least once; goal maintenance: fraction of an
    episode's steps at the goal, averaged over episodes; average distance: mean over steps, then
    over episodes.
    """
    success = success.astype(jnp.float32)
    return {
        "success": jnp.mean(jnp.max(success, axis=0)),
        "maintenance": jnp.mean(jnp.mean(success, axis=0)),
        "distance": jnp.mean(jnp.mean(distance, axis=0)),
    }


def layout_keys(keys, evaluation: bool):
    """``keys`` (..., 2) as the reset keys of a task that draws a layout per episode: the low bit of
    each key's last word cleared for training, set for evaluation. The two sets of keys are
    disjoint, so no evaluation episode's layout is drawn from a key any training episode used."""
    typed = jax.dtypes.issubdtype(keys.dtype, jax.dtypes.prng_key)
    data = jax.random.key_data(keys) if typed else keys
    word = data[..., -1]
    word = word | jnp.uint32(1) if evaluation else word & jnp.uint32(0xFFFFFFFE)
    data = data.at[..., -1].set(word)
    return jax.random.wrap_key_data(data) if typed else data


def start_episodes(task, goals, key):
    """Fresh evaluation episodes, one per row of ``goals`` (N, D), reset from ``key``: (env states,
    goals). Where the task draws its layouts, on layouts of evaluation keys (``layout_keys``), each
    commanded its own evaluation goal (``task.episode_goal``)."""
    keys = jax.random.split(key, goals.shape[0])
    if not task.drawn:
        return jax.vmap(task.reset)(keys), goals
    env = jax.vmap(task.reset)(layout_keys(keys, evaluation=True))
    return env, jax.vmap(task.episode_goal)(env)


def rollout(task, policy, goals, key):
    """Run one full episode (task.episode_length steps) per goal; policy(obs, goals, key) -> actions.

    On a task that is a distribution of layouts (``task.drawn``) each episode runs on a layout drawn
    from an evaluation key (``layout_keys``) and is commanded its own evaluation goal
    (``task.episode_goal``): ``goals`` (N, D) then only gives the number of episodes.
    Returns per-step arrays (T, N): success, x-y distance, and full-state distance (or x-y again).
    Episodes never end early: goal maintenance counts the whole episode.
    """
    k_reset, k_act = jax.random.split(key)
    env, goals = start_episodes(task, goals, k_reset)

    def step(env, k):
        env, _ = jax.vmap(task.step)(env, policy(env.obs, goals, k))
        succ = jax.vmap(task.success)(env.obs, goals)
        dist = jax.vmap(task.distance)(env.obs, goals)
        full = jax.vmap(task.full_distance)(env.obs, goals) if task.full_distance is not None else dist
        return env, (succ, dist, full)

    _, out = jax.lax.scan(step, env, jax.random.split(k_act, task.episode_length))
    return out


def policy_metrics(task, policies: dict, sets, goals, n: int, key) -> dict:
    """``{set}/{metric}{suffix}`` of each policy (``{suffix: policy}``) over ``n`` episodes per set, the
    sets' goals one after another in ``goals`` (len(sets) * n, D)."""
    metrics = {}
    for suffix, policy in policies.items():
        succ, dist, full = rollout(task, policy, goals, key)
        for i, s in enumerate(sets):
            sl = slice(i * n, (i + 1) * n)
            for k, v in episode_metrics(succ[:, sl], dist[:, sl]).items():
                metrics[f"{s}/{k}{suffix}"] = v
            if task.full_distance is not None:
                metrics[f"{s}/full_distance{suffix}"] = jnp.mean(full[:, sl])
    return metrics


def goal_diversity(goals, valid):
    """How greedy a curriculum is: the number of distinct commanded goals among ``goals`` (L, D) where
    ``valid`` (L,) is set, and the share of them on the single most common one.

    Rows are compared exactly (the strategies command stored goals, so a repeat is an exact copy),
    through a fixed random projection: equal rows always match, distinct ones collide with
    negligible probability.
    """
    L = goals.shape[0]
    proj = jax.random.normal(jax.random.PRNGKey(0), (goals.shape[-1],), jnp.float32)
    h = jnp.where(valid, goals.astype(jnp.float32) @ proj, jnp.inf)
    h = jnp.sort(h)
    n = jnp.sum(valid)
    new = jnp.concatenate([jnp.ones(1, bool), h[1:] != h[:-1]]) & (jnp.arange(L) < n)
    seg = jnp.cumsum(new) - 1
    counts = jax.ops.segment_sum((jnp.arange(L) < n).astype(jnp.float32), seg, num_segments=L)
    return jnp.sum(new).astype(jnp.float32), jnp.max(counts) / jnp.maximum(n, 1)


def rank_correlation(x, y, mask=None):
    """Spearman's rank correlation of two (N,) arrays, ties given their average rank; NaN where
    either is constant (e.g. crl's equal scores). With ``mask`` (N,) bool, over the masked entries only."""
    m = jnp.ones(x.shape[0], jnp.float32) if mask is None else mask.astype(jnp.float32)
    n = jnp.sum(m)

    def ranks(v):
        less = jnp.sum(m[None, :] * (v[None, :] < v[:, None]), axis=1)
        equal = jnp.sum(m[None, :] * (v[None, :] == v[:, None]), axis=1)
        return less + 0.5 * (equal - 1)

    rx, ry = (ranks(x) - (n - 1) / 2) * m, (ranks(y) - (n - 1) / 2) * m
    den = jnp.sqrt(jnp.sum(rx ** 2) * jnp.sum(ry ** 2))
    return jnp.where(den > 0, jnp.sum(rx * ry) / jnp.where(den > 0, den, 1.0), jnp.nan)


def first_found(found_slices: dict, carry, seeds) -> dict:
    """Per evaluation set and seed, the env step at which each of its goals was first achieved in
    training (None: never), from the carry's record."""
    found = np.asarray(jax.device_get(carry.first_found))
    return {name: {str(s): [int(v) if v >= 0 else None for v in found[i, sl]] for i, s in enumerate(seeds)}
            for name, sl in found_slices.items()}

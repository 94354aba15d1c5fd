"""The paper's three metrics over parallel evaluation episodes (DESIGN.md, "Metrics"): evaluation
episodes started on the task's evaluation layouts, run for the whole time limit, and summarised."""

from __future__ import annotations

import jax
import jax.numpy as jnp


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


def start_episodes(task, goals, key):
    """Fresh evaluation episodes, one per row of ``goals`` (N, D), reset from ``key``: (env states,
    goals). Where the task draws its layouts, on evaluation layouts (``Task.eval_reset``), each
    commanded its own evaluation goal (``task.episode_goal``)."""
    env = jax.vmap(task.eval_reset)(jax.random.split(key, goals.shape[0]))
    return env, (jax.vmap(task.episode_goal)(env) if task.drawn else goals)


def rollout(task, policy, goals, key):
    """Run one full episode (task.episode_length steps) per goal; policy(obs, goals, key) -> actions.

    On a task that is a distribution of layouts (``task.drawn``) each episode runs on a layout drawn
    of an evaluation key (``Task.eval_reset``) and is commanded its own evaluation goal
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

"""How well a Navix run's critic ranks the actions, against the run's own replay buffer.

    python benchmarks/navix_rank_fit.py RUN_DIR [--min-samples 30]

For every (player cell, direction) state in the buffer: the empirical discounted occupancy of the
evaluation goal's cell after each action (over the transitions that took it, within their episode,
at the run's gamma), against f(s, a, g) at one observation of that state. Printed: over the states
with at least three actions of --min-samples samples and a spread of at least 0.5 nats, the fraction
where the critic's (and the actor's) best action is the data's best, and the mean Spearman
correlation of f with the log occupancy. A critic can only be as good as this allows: a low figure
is a critic that does not fit its data, a high one with a failing policy is a loop in the data.
Reloads the newest checkpoint of RUN_DIR (its first seed); Empty-like tasks (the player's cell is
the goal) only.
"""

import argparse

import jax
import jax.numpy as jnp
import numpy as np
from scipy.stats import spearmanr

from ucgr.crl.networks import paired_energy
from ucgr.envs.navix import CHANNEL_MAX, TAG_PLAYER
from ucgr.render import load_run


def buffer_in_time_order(buf):
    cnt, ptr, cap = int(buf.count), int(buf.ptr), buf.obs.shape[0]
    order = (np.arange(cnt) + (ptr - cnt)) % cap
    return [np.asarray(x)[order] for x in (buf.obs, buf.action, buf.next_goal, buf.ep_id)]


def discounted_hits(hit, ep, gamma):
    """(1 - gamma) sum_k gamma^k hit[t + k] within each episode, for every (t, env)."""
    q, acc = np.zeros(hit.shape), np.zeros(hit.shape[1])
    for t in range(hit.shape[0] - 1, -1, -1):
        same = (ep[t] == ep[t + 1]) if t + 1 < hit.shape[0] else np.zeros(hit.shape[1], bool)
        acc = hit[t] + gamma * np.where(same, acc, 0.0)
        q[t] = (1 - gamma) * acc
    return q


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("run_dir")
    ap.add_argument("--min-samples", type=int, default=30)
    args = ap.parse_args()
    tr, carry = load_run(args.run_dir)
    task, L, ls, A = tr.task, tr.learner, carry.learner, tr.task.action_dim
    goal = np.asarray(task.eval_goals["easy"][0])
    obs, act, next_goal, ep = buffer_in_time_order(carry.buffer)
    grid = np.round(obs.reshape(obs.shape[:2] + (-1, 3)) * CHANNEL_MAX)
    cell = np.argmax(grid[..., 0] == TAG_PLAYER, -1)
    direction = np.take_along_axis(grid[..., 2], cell[..., None], -1)[..., 0]
    q = discounted_hits(np.all(np.round(next_goal[..., :2]) == goal[:2], -1), ep, tr.cfg.gamma)
    g = jnp.asarray(goal)[None]

    @jax.jit
    def look(o):
        sa = L.encode_sa(ls.critic, jnp.repeat(o[None], A, 0), jnp.arange(A))
        f = paired_energy(sa, jnp.repeat(L.encode_g(ls.critic, g), A, 0), tr.cfg.energy)
        return f, L.policy_out(ls.actor, o[None], g)[0]

    key = cell * 4 + direction
    n = agree_critic = agree_actor = 0
    rhos = []
    for k in np.unique(key):
        m = key == k
        emp = np.full(A, np.nan)
        for a in range(A):
            if (m & (act == a)).sum() >= args.min_samples:
                emp[a] = np.log(q[m & (act == a)].mean() + 1e-6)
        ok = ~np.isnan(emp)
        if ok.sum() < 3 or np.nanmax(emp) - np.nanmin(emp) < 0.5:
            continue
        t, e = np.argwhere(m)[0]
        f, logits = (np.asarray(x) for x in look(jnp.asarray(obs[t, e])))
        best = np.nanargmax(emp)
        n += 1
        agree_critic += np.argmax(np.where(ok, f, -np.inf)) == best
        agree_actor += np.argmax(np.where(ok, logits, -np.inf)) == best
        rhos.append(spearmanr(emp[ok], f[ok])[0])
    if n == 0:
        print("no state has enough samples")
        return
    print(f"states {n}  critic's best = data's best: {agree_critic / n:.3f}  actor's best = data's best: "
          f"{agree_actor / n:.3f}  mean Spearman(f, log occupancy): {np.nanmean(rhos):.3f}")


if __name__ == "__main__":
    main()

"""Print a Navix run's greedy trajectory towards its evaluation goal, with f(s, a, g) for every action.

    python benchmarks/navix_greedy_trace.py RUN_DIR [--steps 40] [--follow actor|critic]

Reloads the newest checkpoint of RUN_DIR (its first seed). Use it to tell a critic that ranks the actions
badly from a greedy policy caught in a loop.
"""

import argparse

import jax
import jax.numpy as jnp
import numpy as np

from ucgr.crl.networks import paired_energy
from ucgr.render import load_run


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("run_dir")
    ap.add_argument("--steps", type=int, default=40)
    ap.add_argument("--follow", choices=("actor", "critic"), default="actor",
                    help="take the actor's most likely action, or the action of highest f(s, a, g)")
    args = ap.parse_args()
    tr, carry = load_run(args.run_dir)
    cfg, ls, L, task = tr.cfg, carry.learner, tr.learner, tr.task
    goal = jnp.asarray(task.eval_goals["easy"][0])
    n = task.action_dim

    @jax.jit
    def look(obs):
        logits = L.policy_out(ls.actor, obs[None], goal[None])[0]
        sa = L.encode_sa(ls.critic, jnp.repeat(obs[None], n, 0), jnp.arange(n))
        q = paired_energy(sa, jnp.repeat(L.encode_g(ls.critic, goal[None]), n, 0), cfg.energy)
        return jax.nn.softmax(logits), q, task.goal_of(obs)

    env = task.reset(jax.random.PRNGKey(0))
    print("goal", np.asarray(goal))
    for t in range(args.steps):
        pi, q, g = look(env.obs)
        a = int(jnp.argmax(pi if args.follow == "actor" else q))
        print(f"{t:3d} at {np.asarray(g)[:2]} action {a}  pi {np.round(np.asarray(pi), 2)}  f {np.round(np.asarray(q), 2)}")
        env, _ = task.step(env, jnp.asarray(a))


if __name__ == "__main__":
    main()

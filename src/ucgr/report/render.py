"""``ucgr render RUN_DIR``: what the trained agent does, as pictures.

Reloads the newest checkpoint of a run, rolls out a few evaluation episodes per evaluation set
(``easy`` and ``hard``) with the deterministic policy, and writes

- ``render/trajectories.png``: a top-down picture of the maze with every episode's x-y path, its
  goal and whether it reached it (any task with a maze layout);
- ``render/episodes.html``: for the Brax ant, Brax's own 3-D HTML viewer playing the episodes one
  after another (the page loads the viewer's script from the web when opened).
"""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ucgr.errors import ConfigError
from ucgr.training.evaluate import start_episodes


class _Frame(NamedTuple):
    x: object   # brax.base.Transform of every body: all brax.io.html needs from a state


def load_run(run_dir: Path):
    """(trainer, state of seed 0) restored from the newest checkpoint of ``run_dir``."""
    from ucgr.training.restore import open_run

    run = open_run(run_dir)
    return run.trainer, jax.tree.map(lambda x: x[0], run.state)


def rollout(trainer, actor, goals, key, steps: int):
    """Deterministic-policy episodes towards ``goals`` (N, D): per-step obs (T+1, N, obs) and, for
    the ant, body transforms (T+1, N, bodies, ...) for the HTML viewer; also success (T, N) and the
    goals (a task that draws its layouts: each episode's own, on evaluation layouts)."""
    task = trainer.task
    keep_x = hasattr(task, "brax_sys")

    def xs(env):
        return (env.pipeline_state.x.pos, env.pipeline_state.x.rot) if keep_x else ()

    @jax.jit
    def run(actor, goals, key):
        env, goals = start_episodes(task, goals, key)   # as evaluation starts them

        def step(env, _):
            act = trainer.learner.act(actor, env.obs, goals, None, deterministic=True)
            env, _ = jax.vmap(task.step)(env, act)
            return env, (env.obs, jax.vmap(task.success)(env.obs, goals), xs(env))

        env_last, (obs, succ, x) = jax.lax.scan(step, env, None, length=steps)
        first = jax.tree.map(lambda a: a[None], (env.obs, xs(env)))
        obs = jnp.concatenate([first[0], obs])
        x = jax.tree.map(lambda a, b: jnp.concatenate([a, b]), first[1], x)
        return obs, succ, x, goals

    return jax.device_get(run(actor, goals, key))


def write_html(sys, pos, rot, path: Path, every: int = 1) -> Path:
    """Brax's HTML viewer for body transforms ``pos`` (T, bodies, 3), ``rot`` (T, bodies, 4)."""
    from brax.base import Transform
    from brax.io import html

    frames = [_Frame(Transform(pos=jnp.asarray(pos[t]), rot=jnp.asarray(rot[t]))) for t in range(0, len(pos), every)]
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(html.render(sys, frames, height=600))
    return path


def trajectories_png(task, obs, goals, success, labels, path: Path, title: str = "") -> Path:
    """Top-down x-y paths (obs (T, N, >=2)) over the maze, one colour per episode; where the task
    draws a layout per episode (``task.layout_of``), one panel per episode over its own layout."""
    import matplotlib.pyplot as plt

    from ucgr.runs.frames import draw_walls

    lay, size, N = task.layout, task.cell_size, obs.shape[1]
    own = task.layout_of is not None
    fig, axes = plt.subplots(1, N if own else 1, squeeze=False, dpi=100,
                             figsize=((1.0 + 0.45 * lay.width) * N + 2.5 if own else 3.5 + 0.7 * lay.width,
                                      1.0 + (0.45 if own else 0.7) * lay.height))
    colors = plt.cm.tab10(np.arange(N) % 10)
    gxy = np.asarray(task.goal_xy(np.asarray(goals)))
    exts = [draw_walls(ax, task.layout_of(np.asarray(obs[0, n])) if own else lay, size)
            for n, ax in enumerate(axes[0])]
    for n in range(N):
        ax = axes[0, n if own else 0]
        xy = np.asarray(task.goal_xy(task.goal_of(obs[:, n])))
        ok = bool(np.any(success[:, n]))
        ax.plot(xy[:, 1], xy[:, 0], color=colors[n], lw=1.0, alpha=0.85, zorder=3,
                label=f"{labels[n]} goal {n}: {'reached' if ok else 'missed'}")
        ax.scatter([xy[-1, 1]], [xy[-1, 0]], color=colors[n], s=14, zorder=4)
        ax.scatter([gxy[n, 1]], [gxy[n, 0]], color=colors[n], marker="*" if ok else "X", s=120,
                   edgecolors="black", linewidths=0.6, zorder=5)
    for n, (ax, ext) in enumerate(zip(axes[0], exts)):
        st = np.asarray(task.goal_xy(task.goal_of(obs[0, n]))) if own else task.start_xy
        ax.scatter([st[1]], [st[0]], s=80, c="orange", marker="o", edgecolors="black", zorder=6,
                   label="start" if n == 0 else None)
        ax.set_xlim(ext[0], ext[1])
        ax.set_ylim(ext[2], ext[3])
        ax.set_aspect("equal")
        ax.set_xlabel("y")
        ax.set_ylabel("x")
    fig.suptitle(title, fontsize=9)
    fig.legend(loc="upper right", fontsize=6)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path


def render(run_dir, episodes: int = 3, steps: int = 0, seed: int = 0, every: int = 2, echo=print) -> dict:
    """Write the run's renders; returns {"png": path, "html": path or None, "success": {...}, "goals":
    the episodes' goals (N, D)}."""
    run_dir = Path(run_dir)
    trainer, state = load_run(run_dir)
    task = trainer.task
    if task.layout is None:
        raise ConfigError(f"task {task.name} has no maze layout to draw")
    steps = steps or task.episode_length
    goals, labels = [], []
    for s in (("easy",) if task.drawn else ("easy", "hard")):   # drawn: one set, each episode's own goal
        if task.drawn:
            goals.append(np.repeat(np.asarray(task.eval_goals[s][:1], np.float32), episodes, axis=0))
            labels += [s] * episodes
            continue
        g = np.asarray(task.eval_goals[s], np.float32)
        pick = np.linspace(0, len(g) - 1, min(episodes, len(g))).round().astype(int)
        goals.append(g[pick])
        labels += [s] * len(pick)
    goals = np.concatenate(goals)
    obs, succ, x, goals = rollout(trainer, state.carry.learner.actor, jnp.asarray(goals), jax.random.PRNGKey(seed), steps)
    out = run_dir / "render"
    rates = {s: float(np.mean([np.any(succ[:, n]) for n in range(len(labels)) if labels[n] == s]))
             for s in dict.fromkeys(labels)}
    rates.setdefault("hard", rates["easy"])   # one evaluation set (Navix): easy and hard are the same
    png = trajectories_png(task, obs, goals, succ, labels, out / "trajectories.png",
                           title=f"{task.name} {trainer.cfg.method} ({task.goal_space} goals): "
                                 f"{steps} steps, easy {rates['easy']:.2f}, hard {rates['hard']:.2f}")
    echo(f"wrote {png}")
    html_path = None
    if hasattr(task, "brax_sys"):
        pos, rot = x
        # Episodes one after another: (N, T, bodies, ...) -> (N*T, bodies, ...)
        pos = np.concatenate([pos[:, n] for n in range(pos.shape[1])])
        rot = np.concatenate([rot[:, n] for n in range(rot.shape[1])])
        html_path = write_html(task.brax_sys, pos, rot, out / "episodes.html", every=every)
        echo(f"wrote {html_path} ({len(labels)} episodes of {steps} steps, one after another)")
    return {"png": png, "html": html_path, "success": rates, "goals": np.asarray(goals)}

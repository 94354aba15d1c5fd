"""Pictures: curriculum frames (maze, achieved goals, commanded goals, strategy score) and curves."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

_SCORE_LABEL = {"ucgr": "MinLSE S(g) (low = chosen)", "mega": "KDE log-density (low = chosen)",
                "crl": "-log density of the desired goals"}


def _draw_walls(ax, layout, size):
    walls = np.asarray(layout.walls, float)
    h, w = walls.shape
    # Cell (i, j) is centred at (i*size, j*size); x (= i) runs down, y (= j) runs right, as in the text grid.
    ext = (-0.5 * size, (w - 0.5) * size, (h - 0.5) * size, -0.5 * size)
    ax.imshow(np.ma.masked_where(walls == 0, walls), cmap="Greys", vmin=0, vmax=1.2, extent=ext,
              interpolation="nearest", zorder=2)
    return ext


def curriculum_frame(trainer, picture: dict, path: Path, index: int):
    """One PNG: the strategy's score heatmap, achieved goals, and goals commanded since the last eval."""
    task, cfg = trainer.task, trainer.cfg
    lay, size = task.layout, task.cell_size
    fig, ax = plt.subplots(figsize=(1.0 + 0.55 * lay.width, 0.8 + 0.55 * lay.height), dpi=90)
    ext = (-0.5 * size, (lay.width - 0.5) * size, (lay.height - 0.5) * size, -0.5 * size)
    if "score" in picture:
        s = np.asarray(picture["score"], float).reshape(lay.height * 6, lay.width * 6)
        s = np.where(np.isfinite(s), s, np.nan)
        im = ax.imshow(s, cmap="viridis_r", extent=ext, interpolation="bilinear", zorder=1)
        fig.colorbar(im, ax=ax, fraction=0.04, pad=0.02).set_label(_SCORE_LABEL.get(cfg.method, "score"), fontsize=7)
    _draw_walls(ax, lay, size)
    xy = lambda g: np.asarray(task.goal_xy(np.asarray(g)))
    ach = xy(picture["achieved"])
    ax.scatter(ach[:, 1], ach[:, 0], s=2, c="white", alpha=0.35, lw=0, zorder=3, label="achieved")
    n = int(picture["commanded_n"])
    if n > 0:
        cmd = xy(picture["commanded"][:n])
        ax.scatter(cmd[:, 1], cmd[:, 0], s=10, c="red", marker="x", lw=0.8, zorder=4, label=f"commanded ({n})")
    st = task.start_xy
    ax.scatter([st[1]], [st[0]], s=60, c="orange", marker="*", zorder=5, label="start")
    ax.set_xlim(ext[0], ext[1])
    ax.set_ylim(ext[2], ext[3])
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_title(f"{task.name} {cfg.method}: evaluation {index}", fontsize=9)
    ax.legend(loc="lower left", fontsize=6, framealpha=0.7, bbox_to_anchor=(0, 1.04, 1, 0.2), ncol=3, mode="expand")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def curriculum_gif(run_dir: Path, out: Path | None = None, fps: float = 2.0) -> Path:
    """Assemble a run's curriculum frames into one animated GIF."""
    from PIL import Image

    run_dir = Path(run_dir)
    frames = sorted((run_dir / "curriculum").glob("eval_*.png"))
    if not frames:
        raise FileNotFoundError(f"no curriculum frames in {run_dir / 'curriculum'}")
    images = [Image.open(f).convert("RGB") for f in frames]
    w = max(i.width for i in images)
    h = max(i.height for i in images)
    images = [i if i.size == (w, h) else i.resize((w, h)) for i in images]
    out = Path(out) if out else run_dir / "curriculum.gif"
    images[0].save(out, save_all=True, append_images=images[1:], duration=int(1000 / fps), loop=0)
    return out


def training_curves(rows: list[dict], path: Path, title: str = ""):
    """Success per evaluation set over environment steps, for one run (mean and std over seeds)."""
    fig, axes = plt.subplots(1, 3, figsize=(11, 3.2), dpi=100)
    steps = sorted({r["env_steps"] for r in rows})
    for ax, metric, label in zip(axes, ("success", "maintenance", "distance"),
                                 ("success rate", "goal maintenance", "average distance")):
        for s, color in (("easy", "tab:blue"), ("hard", "tab:red")):
            key = f"{s}/{metric}"
            vals = np.array([[r[key] for r in rows if r["env_steps"] == x] for x in steps])
            m, sd = vals.mean(1), vals.std(1)
            ax.plot(steps, m, color=color, label=s)
            ax.fill_between(steps, m - sd, m + sd, color=color, alpha=0.2)
        ax.set_xlabel("environment steps")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0].legend()
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)

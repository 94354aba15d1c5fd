"""Live curriculum frames: one picture per evaluation of a running Trainer (maze, achieved goals,
commanded goals, the strategy's score and its frontier panel), drawn by the runner; and the GIF of
a finished run's frames (``ucgr curriculum``). The after-the-fact figures are in :mod:`ucgr.report.plots`."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.ticker  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

_SCORE_LABEL = {"ucgr": "MinLSE S(g) (low = chosen)", "mega": "KDE log-density (low = chosen)",
                "crl": "-log density of the desired goals", "achieved": "none (uniform over achieved goals)"}


def draw_walls(ax, layout, size):
    """The layout's walls on ``ax`` (cells ``size`` wide); returns the image's extent."""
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
    frontier = _has_frontier(picture)
    extra = 2.6 if frontier else 0.0
    fig = plt.figure(figsize=(1.0 + 0.55 * lay.width + extra, 0.8 + 0.55 * lay.height), dpi=90)
    if frontier:
        grid = fig.add_gridspec(1, 2, width_ratios=[1.0 + 0.55 * lay.width, extra])
        ax = fig.add_subplot(grid[0])
        _frontier_panel(fig.add_subplot(grid[1]), picture, cfg.method)
    else:
        ax = fig.add_subplot()
    ext = (-0.5 * size, (lay.width - 0.5) * size, (lay.height - 0.5) * size, -0.5 * size)
    if "score" in picture:
        s = np.asarray(picture["score"], float).reshape(lay.height * 6, lay.width * 6)
        s = np.where(np.isfinite(s), s, np.nan)
        im = ax.imshow(s, cmap="viridis_r", extent=ext, interpolation="bilinear", zorder=1)
        fig.colorbar(im, ax=ax, fraction=0.04, pad=0.02).set_label(_SCORE_LABEL.get(cfg.method, "score"), fontsize=7)
    draw_walls(ax, lay, size)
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
    # The legend sits in a row above the maze, so the title is lifted clear of it; a grey legend
    # background keeps the white "achieved" dots visible there.
    diversity = (f": {int(picture['distinct'])} distinct goals, top {100 * float(picture['top_share']):.0f}%"
                 if "distinct" in picture else "")
    # commands reached; steps on a goal already reached; buffer states at an evaluation goal
    reach = (f"\nreached {100 * float(picture['commanded_reached']):.0f}%, parked "
             f"{100 * float(picture['at_goal_share']):.0f}%, at eval goal "
             f"{100 * float(picture['eval_goal_found']):.1f}%" if "at_goal_share" in picture else "")
    ax.set_title(f"{task.name} {cfg.method}, evaluation {index}{diversity}{reach}", fontsize=7 if reach else 8,
                 pad=20 + 8 * bool(reach))
    ax.legend(loc="lower left", fontsize=6, facecolor="0.6", framealpha=0.9, markerscale=1.5,
              bbox_to_anchor=(0, 1.02, 1, 0.2), ncol=3, mode="expand")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def _has_frontier(picture) -> bool:
    s = np.asarray(picture.get("cand_scores", []), float)
    return s.size > 1 and np.isfinite(s).sum() > 1 and np.nanstd(np.where(np.isfinite(s), s, np.nan)) > 0


def _frontier_panel(ax, picture, method):
    """Does the score see the frontier? Each candidate's score against its cell's buffer visits."""
    s = np.asarray(picture["cand_scores"], float)
    v = np.asarray(picture["cand_visits"], float)
    ok = np.isfinite(s)
    ax.scatter(v[ok] + 1, s[ok], s=3, alpha=0.4, lw=0)
    ax.set_xscale("log")
    ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
    ax.set_xlabel("buffer goals in the candidate's cell (+1)", fontsize=6)
    ax.set_ylabel(_SCORE_LABEL.get(method, "score"), fontsize=6)
    ax.tick_params(labelsize=6)
    # the evaluation's own curriculum/score_visits_corr, not a second computation here
    ax.set_title(f"candidates: rank corr. {float(picture.get('frontier_corr', np.nan)):+.2f}", fontsize=7)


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

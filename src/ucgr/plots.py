"""Pictures: curriculum frames (maze, achieved goals, commanded goals, strategy score) and curves."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.ticker  # noqa: E402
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
    # The legend sits in a row above the maze, so the title is lifted clear of it; a grey legend
    # background keeps the white "achieved" dots visible there.
    diversity = (f": {int(picture['distinct'])} distinct goals, top {100 * float(picture['top_share']):.0f}%"
                 if "distinct" in picture else "")
    ax.set_title(f"{task.name} {cfg.method}, evaluation {index}{diversity}", fontsize=8, pad=20)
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
    ok &= np.isfinite(v)
    r = _spearman(s[ok], v[ok]) if ok.sum() > 2 else float("nan")
    ax.set_title(f"candidates: rank corr. {r:+.2f}", fontsize=7)


def _spearman(x, y) -> float:
    from ucgr.evaluate import rank_correlation

    return float(rank_correlation(np.asarray(x, np.float32), np.asarray(y, np.float32)))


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


# ------------------------------------------------------------------------------------------------
# The paper's figures: one panel per task (and goal space, evaluation set), x = environment steps,
# one colour per method, the mean over seeds as a line and ± one standard deviation as a band.

METRICS = {"success": "success rate (fraction of episodes)",
           "maintenance": "goal maintenance (fraction of steps at the goal)",
           "distance": "average distance to the goal"}
METHOD_COLORS = {"ucgr": "tab:red", "crl": "tab:blue", "mega": "tab:green"}
_METHOD_ORDER = {"ucgr": 0, "mega": 1, "crl": 2}
_NOT_VARIANTS = {"method", "desired", "seed", "run_dir"}
_LINESTYLES = ("-", "--", ":", "-.")


def _distance_unit(env: str) -> str:
    if env.startswith("antmaze"):
        return "m"
    if env.startswith("navix"):
        return "grid cells, Manhattan"
    return "maze cells"


class CellRun:
    """One run directory (one sweep cell, or one ``ucgr train`` run): its configuration and rows."""

    def __init__(self, path: Path):
        import json

        self.path = Path(path)
        cfg = json.loads((self.path / "config.json").read_text()) if (self.path / "config.json").is_file() else {}
        self.seeds = cfg.pop("seeds", None)
        if cfg:
            from ucgr.config import with_defaults

            cfg = with_defaults(cfg)
        self.cfg = cfg
        self.rows = []
        for line in (self.path / "metrics.jsonl").read_text().splitlines():
            try:
                self.rows.append(json.loads(line))
            except json.JSONDecodeError:  # a row cut short: ignored
                break
        self.env = cfg.get("env", self.path.name)
        self.goal = cfg.get("goal", "substate")
        self.method = cfg.get("method", "?")
        self.desired = cfg.get("desired", "easy")

    @property
    def same_sets(self) -> bool:
        """Whether the easy and hard sets are one set (Navix): read from the metrics themselves."""
        keys = [k[len("easy/"):] for k in (self.rows[0] if self.rows else {}) if k.startswith("easy/")]
        return bool(self.rows) and all(r.get(f"easy/{k}") == r.get(f"hard/{k}") for r in self.rows for k in keys)

    @property
    def eval_sets(self) -> tuple:
        """The evaluation sets this run is compared on: crl only on the set it trained on."""
        if self.same_sets:
            return ("easy",)
        return (self.desired,) if self.method == "crl" else ("easy", "hard")


def find_runs(paths) -> list[CellRun]:
    """Every run directory in ``paths`` (each a run directory or a folder of them, e.g. a sweep)."""
    runs = []
    for p in paths:
        p = Path(p)
        found = [p] if (p / "metrics.jsonl").is_file() else sorted(q.parent for q in p.rglob("metrics.jsonl"))
        plan = p / "sweep.json"
        if plan.is_file():  # a sweep: its cells in the order of its plan (tasks as the suite lists them)
            import json

            order = {c["name"]: i for i, c in enumerate(json.loads(plan.read_text())["cells"])}
            found.sort(key=lambda q: (order.get(q.name, len(order)), q.name))
        runs += [CellRun(q) for q in found]
    return [r for r in runs if r.rows]


def seed_stats(rows: list[dict], key: str):
    """(x, mean, std, n): over seeds at each environment step where every seed has a row (std: ddof=0)."""
    seeds = sorted({r["seed"] for r in rows})
    by = {}
    for r in rows:
        by.setdefault(r["env_steps"], {})[r["seed"]] = r[key]
    xs = sorted(x for x, v in by.items() if len(v) == len(seeds))
    vals = np.array([[by[x][s] for s in seeds] for x in xs], float).reshape(len(xs), len(seeds))
    return np.array(xs, float), vals.mean(1), vals.std(1), len(seeds)


def panels(runs: list[CellRun], metric: str = "success", eval_set: str | None = None) -> list[dict]:
    """Group runs into panels (task, goal space, evaluation set) and series (method and any setting that
    differs between the panel's runs). Each series carries the arrays it is drawn from."""
    if metric not in METRICS:
        raise ValueError(f"metric must be one of {', '.join(METRICS)}; got {metric!r}")
    groups = {}
    order = []
    for r in runs:
        for s in r.eval_sets:
            if eval_set and s != eval_set and not r.same_sets:
                continue
            k = (r.env, r.goal, s)
            if k not in groups:
                groups[k] = []
                order.append(k)
            groups[k].append(r)
    out = []
    for env, goal, s in order:
        members = groups[(env, goal, s)]
        keys = sorted({k for r in members for k in r.cfg} - _NOT_VARIANTS)
        varying = [k for k in keys if len({repr(r.cfg.get(k)) for r in members}) > 1]
        series = []
        for r in sorted(members, key=lambda r: (_METHOD_ORDER.get(r.method, 9), [repr(r.cfg.get(k)) for k in varying])):
            variant = ", ".join(f"{k}={r.cfg.get(k)}" for k in varying)
            x, m, sd, n = seed_stats(r.rows, f"{s}/{metric}")
            series.append({"label": r.method + (f" ({variant})" if variant else ""), "method": r.method,
                           "variant": variant, "x": x, "mean": m, "std": sd, "seeds": n, "run": str(r.path),
                           "run_obj": r})
        same = all(r.same_sets for r in members)
        title = f"{env} · {goal} goals · " + ("easy = hard evaluation" if same else f"{s} evaluation")
        out.append({"env": env, "goal": goal, "eval_set": s, "title": title, "series": series, "same_sets": same})
    return out


def draw_figure(runs: list[CellRun], metric: str = "success", eval_set: str | None = None, title: str = ""):
    """The figure (a matplotlib Figure) and its panels (the arrays drawn, for checks and tables)."""
    ps = panels(runs, metric, eval_set)
    if not ps:
        raise ValueError("nothing to plot: no run has metrics rows")
    # rows = tasks, columns = (goal space, evaluation set); a single column is laid out as a row
    tasks = list(dict.fromkeys(p["env"] for p in ps))
    cols = list(dict.fromkeys((p["goal"], p["eval_set"]) for p in ps))
    if len(cols) == 1:
        ncols = min(len(tasks), 5)
        nrows = -(-len(tasks) // ncols)
        where = {(p["env"], p["goal"], p["eval_set"]): divmod(tasks.index(p["env"]), ncols) for p in ps}
    else:
        nrows, ncols = len(tasks), len(cols)
        where = {(p["env"], p["goal"], p["eval_set"]): (tasks.index(p["env"]), cols.index((p["goal"], p["eval_set"])))
                 for p in ps}
    fig, axes = plt.subplots(nrows, ncols, figsize=(3.6 * ncols, 2.9 * nrows + 0.9), dpi=110, squeeze=False)
    used = set()
    handles = {}
    for p in ps:
        i, j = where[(p["env"], p["goal"], p["eval_set"])]
        ax = axes[i][j]
        used.add((i, j))
        p["ax"] = ax
        variants = list(dict.fromkeys(s["variant"] for s in p["series"]))
        for s in p["series"]:
            color = METHOD_COLORS.get(s["method"], None)
            ls = _LINESTYLES[variants.index(s["variant"]) % len(_LINESTYLES)]
            (line,) = ax.plot(s["x"], s["mean"], color=color, ls=ls, lw=1.6, label=s["label"],
                              marker="o" if len(s["x"]) < 3 else None, ms=3)
            band = ax.fill_between(s["x"], s["mean"] - s["std"], s["mean"] + s["std"], color=line.get_color(),
                                   alpha=0.2, lw=0)
            s["line"], s["band"] = line, band
            handles.setdefault(s["label"], line)
        ax.set_title(p["title"], fontsize=8)
        ax.set_xlabel("environment steps (per seed)")
        unit = _distance_unit(p["env"])
        ax.set_ylabel(METRICS[metric] + (f" ({unit})" if metric == "distance" else ""), fontsize=8)
        if metric != "distance":
            ax.set_ylim(-0.03, 1.03)
        ax.grid(alpha=0.3)
        ax.ticklabel_format(axis="x", style="sci", scilimits=(0, 3))
        ax.ticklabel_format(axis="y", useOffset=False)
    for i in range(nrows):
        for j in range(ncols):
            if (i, j) not in used:
                axes[i][j].set_visible(False)
    seeds = sorted({s["seeds"] for p in ps for s in p["series"]})
    n = "/".join(map(str, seeds))
    fig.suptitle((title + ": " if title else "") + f"{METRICS[metric].split(' (')[0]}, mean ± 1 std over {n} "
                 f"seed{'s' if seeds != [1] else ''}", fontsize=11)
    fig.legend(list(handles.values()), list(handles.keys()), loc="upper center", ncol=min(len(handles), 6),
               bbox_to_anchor=(0.5, 1 - 0.3 / (2.9 * nrows + 0.9)), fontsize=9, frameon=False)
    fig.tight_layout(rect=(0, 0, 1, 1 - 0.5 / (2.9 * nrows + 0.9)))
    return fig, ps


def save_figure(fig, stem: Path) -> list[Path]:
    stem = Path(stem)
    stem.parent.mkdir(parents=True, exist_ok=True)
    paths = [stem.with_suffix(".png"), stem.with_suffix(".pdf")]
    for p in paths:
        fig.savefig(p, bbox_inches="tight")
    plt.close(fig)
    return paths


def final_table(runs: list[CellRun], eval_set: str | None = None) -> list[dict]:
    """Each cell's final metrics (its last evaluation), mean ± std over seeds, per evaluation set."""
    out = []
    ps = {m: panels(runs, m, eval_set) for m in METRICS}
    for pi, p in enumerate(ps["success"]):
        for si, s in enumerate(p["series"]):
            r = s["run_obj"]
            row = {"task": p["env"], "goal": p["goal"], "eval_set": "easy=hard" if p["same_sets"] else p["eval_set"],
                   "method": s["method"], "settings": s["variant"], "seeds": s["seeds"],
                   "env_steps": int(s["x"][-1]) if len(s["x"]) else 0, "run": r.path.name}
            for m in METRICS:
                sm = ps[m][pi]["series"][si]
                row[f"{m}_mean"] = float(sm["mean"][-1]) if len(sm["mean"]) else float("nan")
                row[f"{m}_std"] = float(sm["std"][-1]) if len(sm["std"]) else float("nan")
            out.append(row)
    return out


def write_table(rows: list[dict], stem: Path) -> list[Path]:
    import csv

    stem = Path(stem)
    stem.parent.mkdir(parents=True, exist_ok=True)
    md, cs = stem.with_suffix(".md"), stem.with_suffix(".csv")
    with open(cs, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0].keys()) if rows else ["task"])
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})
    lines = ["| task | goals | evaluation | method | settings | seeds | env steps | success | maintenance | distance |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        cells = [f"{r[f'{m}_mean']:.3f} ± {r[f'{m}_std']:.3f}" for m in METRICS]
        lines.append(f"| {r['task']} | {r['goal']} | {r['eval_set']} | {r['method']} | {r['settings'] or '—'} | "
                     f"{r['seeds']} | {r['env_steps']:,} | " + " | ".join(cells) + " |")
    md.write_text("Final evaluation of each cell: mean ± std over seeds (std with ddof=0).\n\n" + "\n".join(lines) + "\n")
    return [md, cs]


def report(paths, out: Path, metrics=("success",), eval_set: str | None = None, title: str = "") -> list[Path]:
    """Figures (PNG and PDF, one per metric) and the final-metrics table (Markdown and CSV) into ``out``."""
    runs = find_runs(paths)
    if not runs:
        raise FileNotFoundError(f"no run with metrics rows in {', '.join(map(str, paths))}")
    out = Path(out)
    written = []
    suffix = f"_{eval_set}" if eval_set else ""
    for m in metrics:
        fig, _ = draw_figure(runs, m, eval_set, title)
        written += save_figure(fig, out / f"{m}{suffix}")
    written += write_table(final_table(runs, eval_set), out / f"final{suffix}")
    return written

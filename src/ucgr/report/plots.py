"""After-the-fact pictures of finished runs: training curves and the paper's figures.

The run cells they are drawn from (found, pooled, grouped into panels) and the final-metrics table
written beside them are :mod:`ucgr.report.cells`; the live curriculum frames the runner draws are in
:mod:`ucgr.runs.frames`.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ucgr.envs import registry as task_registry  # noqa: E402
from ucgr.report import stats  # noqa: E402
from ucgr.report.cells import METRICS, CellRun, final_metrics, find_runs, panels, write_final_table  # noqa: E402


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

METHOD_COLORS = {"ucgr": "tab:red", "crl": "tab:blue", "mega": "tab:green", "achieved": "tab:gray"}
_LINESTYLES = ("-", "--", ":", "-.")


def _distance_unit(env: str) -> str:
    return task_registry.distance_unit(env)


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
            lo, hi = s["mean"] - s["std"], s["mean"] + s["std"]
            if metric != "distance":   # a rate's band stays a rate
                lo, hi = np.clip(lo, 0.0, 1.0), np.clip(hi, 0.0, 1.0)
            band = ax.fill_between(s["x"], lo, hi, color=line.get_color(), alpha=0.15, lw=0)
            # the 95% bootstrap interval of the IQM over seeds (hatched, no fill)
            ci = np.array([stats.bootstrap_ci(v) for v in s["values"]]).reshape(-1, 2)
            iqm_band = ax.fill_between(s["x"], ci[:, 0], ci[:, 1], facecolor="none", edgecolor=line.get_color(),
                                       hatch="////", alpha=0.35, lw=0)
            s["line"], s["band"], s["iqm_ci"], s["iqm_band"] = line, band, ci, iqm_band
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
    fig.suptitle((title + ": " if title else "") + f"{METRICS[metric].split(' (')[0]}, mean ± 1 std (band) and "
                 f"the IQM's 95% CI (hatched) over {n} seed{'s' if seeds != [1] else ''}", fontsize=11)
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
    written += write_final_table(final_metrics(runs, eval_set), out / f"final{suffix}")
    return written

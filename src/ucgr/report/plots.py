"""After-the-fact pictures of finished runs: training curves and the paper's figures and tables.

The live curriculum frames the runner draws are in :mod:`ucgr.runs.frames`; run folders are read through
:mod:`ucgr.runs.files`.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ucgr.config import METHODS  # noqa: E402
from ucgr.runs import files as rundir  # noqa: E402
from ucgr.report import stats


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
METHOD_COLORS = {"ucgr": "tab:red", "crl": "tab:blue", "mega": "tab:green", "achieved": "tab:gray"}
_METHOD_ORDER = {"ucgr": 0, "mega": 1, "achieved": 2, "crl": 3}
_NOT_VARIANTS = {"method", "desired"} | rundir.MEASUREMENT
_LINESTYLES = ("-", "--", ":", "-.")


def _concerns(key: str, method: str) -> bool:
    """Whether setting ``key`` changes what ``method`` does: ``mega_*`` only MEGA, ``ucgr_*`` only UCGR
    (so a crl run from before a MEGA setting changed is not drawn as a variant of it)."""
    for m in METHODS:
        if key.startswith(m + "_"):
            return method == m
    return True


def _distance_unit(env: str) -> str:
    from ucgr.envs import registry as tasks

    return tasks.distance_unit(env)


class CellRun:
    """One run directory (one sweep cell, or one ``ucgr train`` run): its configuration and rows."""

    def __init__(self, path: Path):
        self.path = Path(path)
        cfg = rundir.read_config(self.path) or {}
        self.seeds = cfg.pop("seeds", None)
        if cfg:   # resolved, so an unset setting and the same value set are not two variants
            cfg = rundir.effective_settings(cfg)
        self.cfg = cfg
        self.rows = rundir.read_metrics(self.path)
        self.env = cfg.get("env", self.path.name)
        self.goal = cfg.get("goal", "substate")
        self.method = cfg.get("method", "?")
        self.desired = cfg.get("desired", "easy")
        self.pooled = []   # further folders whose seeds pool_runs added to this run's rows

    @property
    def same_sets(self) -> bool:
        """Whether the easy and hard sets are one set (Navix): the task's spec says so, or (a task this
        build does not know) the metrics themselves."""
        from ucgr.envs import registry as tasks

        if tasks.known(self.env):
            return tasks.same_eval_sets(self.env)
        keys = [k[len("easy/"):] for k in (self.rows[0] if self.rows else {}) if k.startswith("easy/")]
        return bool(self.rows) and all(r.get(f"easy/{k}") == r.get(f"hard/{k}") for r in self.rows for k in keys)

    @property
    def eval_sets(self) -> tuple:
        """The evaluation sets this run is compared on: crl only on the set it trained on."""
        return rundir.compared_sets(self.env, self.method, self.desired, self.same_sets)


# Settings that do not make two run folders different configurations to pool seeds across.
_POOL_IGNORED = frozenset({"seed", "run_dir", "checkpoint_every", "keep_checkpoints", "log", "devices"})


def pool_runs(runs: list[CellRun]) -> list[CellRun]:
    """Runs of one configuration on disjoint seeds (say seeds 0-2 in one sweep, 3-7 in another) as
    one run: their rows together, the first run's folder its name. Overlapping seeds stay apart."""
    import json

    out, by = [], {}
    for r in runs:
        key = json.dumps({k: v for k, v in r.cfg.items() if k not in _POOL_IGNORED and _concerns(k, r.method)},
                         sort_keys=True, default=str)
        mine = {row["seed"] for row in r.rows}
        host = next((h for h in by.get(key, []) if not mine & {row["seed"] for row in h.rows}), None)
        if host is None or not r.cfg:
            by.setdefault(key, []).append(r)
            out.append(r)
        else:
            host.rows = host.rows + r.rows
            host.pooled.append(r.path)
    return out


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
    return pool_runs([r for r in runs if r.rows])


def _task_rank() -> dict:
    """Each built-in task's place in the paper's order (the suites' task lists, in turn)."""
    from ucgr.sweep import suites

    names = [t for su in suites.SUITES.values() for t in su.tasks]
    return {t: i for i, t in enumerate(dict.fromkeys(names))}


def seed_values(rows: list[dict], key: str):
    """(x, values (len(x), seeds)): each seed's ``key`` at each environment step where every seed has a row."""
    seeds = sorted({r["seed"] for r in rows})
    by = {}
    for r in rows:
        by.setdefault(r["env_steps"], {})[r["seed"]] = r[key]
    xs = sorted(x for x, v in by.items() if len(v) == len(seeds))
    return np.array(xs, float), np.array([[by[x][s] for s in seeds] for x in xs], float).reshape(len(xs), len(seeds))


def seed_stats(rows: list[dict], key: str):
    """(x, mean, std, n): over seeds at each environment step where every seed has a row (std: ddof=0)."""
    x, vals = seed_values(rows, key)
    return x, vals.mean(1), vals.std(1), vals.shape[1]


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
    rank = _task_rank()
    order.sort(key=lambda k: rank.get(k[0], len(rank)))   # stable: the runs' order within a task
    out = []
    for env, goal, s in order:
        members = groups[(env, goal, s)]
        keys = sorted({k for r in members for k in r.cfg} - _NOT_VARIANTS)
        varying = [k for k in keys
                   if len({repr(r.cfg.get(k)) for r in members if _concerns(k, r.method)}) > 1]
        series = []
        for r in sorted(members, key=lambda r: (_METHOD_ORDER.get(r.method, 9), [repr(r.cfg.get(k)) for k in varying])):
            variant = ", ".join(f"{k}={r.cfg.get(k)}" for k in varying if _concerns(k, r.method))
            x, vals = seed_values(r.rows, f"{s}/{metric}")
            series.append({"label": r.method + (f" ({variant})" if variant else ""), "method": r.method,
                           "variant": variant, "x": x, "mean": vals.mean(1), "std": vals.std(1),
                           "values": vals, "seeds": vals.shape[1], "run": str(r.path), "run_obj": r})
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


def final_table(runs: list[CellRun], eval_set: str | None = None) -> list[dict]:
    """Each cell's final metrics (its last evaluation) per evaluation set: mean ± std over seeds, and
    for success the IQM and mean with 95% bootstrap intervals and each seed's value (``ucgr.report.stats``)."""
    out = []
    ps = {m: panels(runs, m, eval_set) for m in METRICS}
    for pi, p in enumerate(ps["success"]):
        for si, s in enumerate(p["series"]):
            r = s["run_obj"]
            row = {"task": p["env"], "goal": p["goal"], "eval_set": "easy=hard" if p["same_sets"] else p["eval_set"],
                   "method": s["method"], "settings": s["variant"], "seeds": s["seeds"],
                   "env_steps": int(s["x"][-1]) if len(s["x"]) else 0, "run": r.path.name,
                   "pooled": " ".join(q.name if q.name != r.path.name else str(q) for q in r.pooled)}
            for m in METRICS:
                sm = ps[m][pi]["series"][si]
                row[f"{m}_mean"] = float(sm["mean"][-1]) if len(sm["mean"]) else float("nan")
                row[f"{m}_std"] = float(sm["std"][-1]) if len(sm["std"]) else float("nan")
            final = s["values"][-1] if len(s["x"]) else np.zeros(0)
            st = stats.summary(final)
            row.update({f"success_{k}": st[k] for k in ("iqm", "iqm_lo", "iqm_hi", "mean_lo", "mean_hi")})
            row["success_values"] = " ".join(f"{v:.6g}" for v in final)
            out.append(row)
    return out


def _values(row) -> np.ndarray:
    return np.array([float(v) for v in str(row["success_values"]).split()], float)


def comparisons(rows: list[dict]) -> list[dict]:
    """For each panel (task, goal space, evaluation set, budget) and each pair of its cells, the
    probability that a seed of the first beats one of the second at final success, its 95% interval
    and the verdict it gives ("X beats Y": reproduced / contradicted / not separated)."""
    out = []
    groups = {}
    for r in rows:
        groups.setdefault((r["task"], r["goal"], r["eval_set"], int(r["env_steps"])), []).append(r)
    for (task, goal, es, steps), cells in groups.items():
        cells = sorted(cells, key=lambda r: (_METHOD_ORDER.get(r["method"], 9), r["settings"] or ""))
        for i, a in enumerate(cells):
            for b in cells[i + 1:]:
                c = stats.comparison(_values(a), _values(b))
                out.append({"task": task, "goal": goal, "eval_set": es, "env_steps": steps,
                            "x": _label(a), "y": _label(b), **c})
    return out


def _label(row) -> str:
    return row["method"] + (f" ({row['settings']})" if row.get("settings") else "")


def separated_best(rows: list[dict], comps: list[dict]) -> set:
    """Labels (task, goal, eval_set, env_steps, cell) of the cells that beat every other cell of their
    panel with the interval of P(X > Y) above 0.5: the only ones a table may print in bold."""
    best = set()
    for r in rows:
        key = (r["task"], r["goal"], r["eval_set"], int(r["env_steps"]))
        me = _label(r)
        mine = [c for c in comps if (c["task"], c["goal"], c["eval_set"], c["env_steps"]) == key
                and me in (c["x"], c["y"])]
        if mine and all(not c["few"] and ((c["poi_lo"] > 0.5) if c["x"] == me else (c["poi_hi"] < 0.5))
                        for c in mine):
            best.add(key + (me,))
    return best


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
    comps = comparisons(rows)
    best = separated_best(rows, comps)
    lines = ["| task | goals | evaluation | method | settings | seeds | env steps | success IQM [95% CI] | "
             "success mean [95% CI] | success ± std | maintenance | distance |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        bold = "**" if (r["task"], r["goal"], r["eval_set"], int(r["env_steps"]), _label(r)) in best else ""
        cells = [f"{bold}{r['success_iqm']:.2f}{bold} [{r['success_iqm_lo']:.2f}, {r['success_iqm_hi']:.2f}]",
                 f"{r['success_mean']:.2f} [{r['success_mean_lo']:.2f}, {r['success_mean_hi']:.2f}]"]
        cells += [f"{r[f'{m}_mean']:.3f} ± {r[f'{m}_std']:.3f}" for m in METRICS]
        lines.append(f"| {r['task']} | {r['goal']} | {r['eval_set']} | {r['method']} | {r['settings'] or '—'} | "
                     f"{r['seeds']} | {r['env_steps']:,} | " + " | ".join(cells) + " |")
    text = (f"Final evaluation of each cell: success as IQM and mean over seeds with 95% percentile bootstrap "
            f"intervals (bold: a cell separated from every other of its panel, each with at least {stats.MIN_SEEDS} "
            "seeds), and mean ± std (ddof=0) of each metric.\n\n" + "\n".join(lines) + "\n")
    if comps:
        text += ("\nP(X > Y): the probability that a seed of X ends with higher success than one of Y on the same "
                 "panel (ties half), with its 95% bootstrap interval; X beats Y where the interval lies above 0.5 "
                 f"and each has at least {stats.MIN_SEEDS} seeds.\n\n"
                 "| task | goals | evaluation | X | Y | P(X > Y) [95% CI] | X beats Y |\n|---|---|---|---|---|---|---|\n")
        text += "\n".join(f"| {c['task']} | {c['goal']} | {c['eval_set']} | {c['x']} | {c['y']} | {c['poi']:.2f} "
                          f"[{c['poi_lo']:.2f}, {c['poi_hi']:.2f}] | {c['verdict']} |" for c in comps) + "\n"
    md.write_text(text)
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

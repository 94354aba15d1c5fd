"""A sweep's run cells read back: finding and pooling run folders, grouping them into the paper's
panels, and each cell's final success with its intervals, the comparisons between cells and the
final-metrics table (``final.md``, ``final.csv``) that ``ucgr plot`` writes beside its figures.

No matplotlib here (the figures are :mod:`ucgr.report.plots`), so the verdicts' tables
(:mod:`ucgr.report.verdicts`) read run folders without it. Run folders are read through
:mod:`ucgr.runs.files`; the statistics are :mod:`ucgr.report.stats`.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from ucgr.config.settings import METHODS
from ucgr.envs import registry as tasks
from ucgr.report import stats
from ucgr.runs import files as rundir
from ucgr.runs import saved as saved_run
from ucgr.sweep import suites

METRICS = {"success": "success rate (fraction of episodes)",
           "maintenance": "goal maintenance (fraction of steps at the goal)",
           "distance": "average distance to the goal"}
METHOD_ORDER = {"ucgr": 0, "mega": 1, "achieved": 2, "crl": 3}
_NOT_VARIANTS = {"method", "desired"} | saved_run.MEASUREMENT
# Settings that do not make two run folders different configurations to pool seeds across.
_POOL_IGNORED = frozenset({"seed", "run_dir", "checkpoint_every", "keep_checkpoints", "log", "devices"})


def concerns(key: str, method: str) -> bool:
    """Whether setting ``key`` changes what ``method`` does: ``mega_*`` only MEGA, ``ucgr_*`` only UCGR
    (so a crl run from before a MEGA setting changed is not drawn as a variant of it)."""
    for m in METHODS:
        if key.startswith(m + "_"):
            return method == m
    return True


class CellRun:
    """One run directory (one sweep cell, or one ``ucgr train`` run): its configuration and rows."""

    def __init__(self, path: Path):
        self.path = Path(path)
        cfg = rundir.read_config(self.path) or {}
        self.seeds = cfg.pop("seeds", None)
        if cfg:   # resolved, so an unset setting and the same value set are not two variants
            cfg = saved_run.effective_settings(cfg)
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
        if tasks.known(self.env):
            return tasks.same_eval_sets(self.env)
        keys = [k[len("easy/"):] for k in (self.rows[0] if self.rows else {}) if k.startswith("easy/")]
        return bool(self.rows) and all(r.get(f"easy/{k}") == r.get(f"hard/{k}") for r in self.rows for k in keys)

    @property
    def eval_sets(self) -> tuple:
        """The evaluation sets this run is compared on: crl only on the set it trained on."""
        return saved_run.compared_sets(self.env, self.method, self.desired, self.same_sets)


def pool_runs(runs: list[CellRun]) -> list[CellRun]:
    """Runs of one configuration on disjoint seeds (say seeds 0-2 in one sweep, 3-7 in another) as
    one run: their rows together, the first run's folder its name. Overlapping seeds stay apart."""
    out, by = [], {}
    for r in runs:
        key = json.dumps({k: v for k, v in r.cfg.items() if k not in _POOL_IGNORED and concerns(k, r.method)},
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
            order = {c["name"]: i for i, c in enumerate(json.loads(plan.read_text())["cells"])}
            found.sort(key=lambda q: (order.get(q.name, len(order)), q.name))
        runs += [CellRun(q) for q in found]
    return pool_runs([r for r in runs if r.rows])


def task_rank() -> dict:
    """Each built-in task's place in the paper's order (the suites' task lists, in turn)."""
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
    rank = task_rank()
    order.sort(key=lambda k: rank.get(k[0], len(rank)))   # stable: the runs' order within a task
    out = []
    for env, goal, s in order:
        members = groups[(env, goal, s)]
        keys = sorted({k for r in members for k in r.cfg} - _NOT_VARIANTS)
        varying = [k for k in keys
                   if len({repr(r.cfg.get(k)) for r in members if concerns(k, r.method)}) > 1]
        series = []
        for r in sorted(members, key=lambda r: (METHOD_ORDER.get(r.method, 9), [repr(r.cfg.get(k)) for k in varying])):
            variant = ", ".join(f"{k}={r.cfg.get(k)}" for k in varying if concerns(k, r.method))
            x, vals = seed_values(r.rows, f"{s}/{metric}")
            series.append({"label": r.method + (f" ({variant})" if variant else ""), "method": r.method,
                           "variant": variant, "x": x, "mean": vals.mean(1), "std": vals.std(1),
                           "values": vals, "seeds": vals.shape[1], "run": str(r.path), "run_obj": r})
        same = all(r.same_sets for r in members)
        title = f"{env} · {goal} goals · " + ("easy = hard evaluation" if same else f"{s} evaluation")
        out.append({"env": env, "goal": goal, "eval_set": s, "title": title, "series": series, "same_sets": same})
    return out


def final_metrics(runs: list[CellRun], eval_set: str | None = None) -> list[dict]:
    """Each cell's final metrics (its last evaluation) per evaluation set, a dict per row: mean ± std
    over seeds, and for success the IQM and mean with 95% bootstrap intervals and each seed's value
    (``ucgr.report.stats``)."""
    out = []
    ps = {m: panels(runs, m, eval_set) for m in METRICS}
    for pi, p in enumerate(ps["success"]):
        for si, s in enumerate(p["series"]):
            r = s["run_obj"]
            row = {"task": p["env"], "goal": p["goal"], "eval_set": "easy=hard" if p["same_sets"] else p["eval_set"],
                   "method": s["method"], "settings": s["variant"], "seeds": s["seeds"],
                   "env_steps": int(s["x"][-1]) if len(s["x"]) else 0, "run": r.path.name,
                   "eval_episodes": r.cfg.get("eval_episodes"),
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


def success_values(row) -> np.ndarray:
    """A ``final_metrics`` row's (or a final.csv row's) final success of each seed."""
    return np.array([float(v) for v in str(row["success_values"]).split()], float)


def comparisons(rows: list[dict]) -> list[dict]:
    """For each panel (task, goal space, evaluation set, budget) and each pair of its cells, the
    probability that a seed of the first beats one of the second at final success, its 95% interval,
    the one-sided permutation p-values and the verdict they give (``stats.verdict``)."""
    out = []
    groups = {}
    for r in rows:
        groups.setdefault((r["task"], r["goal"], r["eval_set"], int(r["env_steps"])), []).append(r)
    for (task, goal, es, steps), cells in groups.items():
        cells = sorted(cells, key=lambda r: (METHOD_ORDER.get(r["method"], 9), r["settings"] or ""))
        for i, a in enumerate(cells):
            for b in cells[i + 1:]:
                c = stats.comparison(success_values(a), success_values(b), tie=stats.tie_of(
                    *(_episodes(r) for r in (a, b))))
                out.append({"task": task, "goal": goal, "eval_set": es, "env_steps": steps,
                            "x": _label(a), "y": _label(b), **c})
    return out


def _episodes(row) -> int | None:
    """A row's evaluation episodes per set (None where a final.csv from before the column lacks it)."""
    v = row.get("eval_episodes")
    return int(float(v)) if v not in (None, "") else None


def _label(row) -> str:
    return row["method"] + (f" ({row['settings']})" if row.get("settings") else "")


def separated_best(rows: list[dict], comps: list[dict]) -> set:
    """Labels (task, goal, eval_set, env_steps, cell) of the cells that beat every other cell of their
    panel (each comparison's verdict, ``stats.verdict``): the only ones a table may print in bold."""
    best = set()
    for r in rows:
        key = (r["task"], r["goal"], r["eval_set"], int(r["env_steps"]))
        me = _label(r)
        mine = [c for c in comps if (c["task"], c["goal"], c["eval_set"], c["env_steps"]) == key
                and me in (c["x"], c["y"])]
        if mine and all(c["verdict"] == ("reproduced" if c["x"] == me else "contradicted") for c in mine):
            best.add(key + (me,))
    return best


def write_final_table(rows: list[dict], stem: Path) -> list[Path]:
    """``final_metrics``'s rows as STEM.csv (every value) and STEM.md (the table, and a row per pair
    of cells with P(X > Y), its interval, the permutation p and the verdict)."""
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
        n = int(r["seeds"])
        cells = [f"{bold}{r['success_iqm']:.2f}{bold} {stats.interval(r['success_iqm_lo'], r['success_iqm_hi'], n)}",
                 f"{r['success_mean']:.2f} {stats.interval(r['success_mean_lo'], r['success_mean_hi'], n)}"]
        cells += [f"{r[f'{m}_mean']:.3f} ± {r[f'{m}_std']:.3f}" for m in METRICS]
        lines.append(f"| {r['task']} | {r['goal']} | {r['eval_set']} | {r['method']} | {r['settings'] or 'defaults'} | "
                     f"{r['seeds']} | {r['env_steps']:,} | " + " | ".join(cells) + " |")
    text = (f"Final evaluation of each cell: success as IQM and mean over seeds with 95% percentile bootstrap "
            f"intervals ({stats.REPS:,} resamples; — below {stats.MIN_SEEDS} seeds; bold: a cell that beats every "
            "other of its panel by the rule below), and mean ± std (ddof=0) of each metric.\n\n"
            + "\n".join(lines) + "\n")
    if comps:
        text += ("\nP(X > Y): the probability that a seed of X ends with higher success than one of Y on the same "
                 "panel (ties half), with its 95% bootstrap interval; p: the one-sided Mann–Whitney permutation "
                 "p-values of X above Y and of Y above X (exact: every split of the pooled seeds; MC: "
                 f"{stats.PERMUTATIONS:,} seeded random ones). Rule: {stats.RULE}.\n\n"
                 "| task | goals | evaluation | X | Y | P(X > Y) [95% CI] | p: X above Y / Y above X | X beats Y |\n"
                 "|---|---|---|---|---|---|---|---|\n")
        text += "\n".join(f"| {c['task']} | {c['goal']} | {c['eval_set']} | {c['x']} | {c['y']} | {c['poi']:.2f} "
                          f"{stats.interval(c['poi_lo'], c['poi_hi'], *c['n'])} | "
                          f"{stats.p_text(c)} | {c['verdict']} |" for c in comps) + "\n"
    md.write_text(text)
    return [md, cs]

"""The paper's claims as comparisons, and their verdicts drawn from run folders by code.

A claim is a list of comparisons "X beats Y" on one panel (task, goal space, evaluation set) at
final success. Each is judged by the probability of improvement P(X > Y), its 95% bootstrap interval
over the seeds of the two cells and the one-sided Mann-Whitney permutation p-value, by the rule of
``ucgr.report.stats.verdict``; a claim's verdict combines its comparisons' (``combine``, ``CLAIM_RULE``).
Only runs at today's defaults for their task and method count (``off_defaults``); runs of one
configuration on disjoint seeds pool.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ucgr.config.defaults import resolve
from ucgr.config.settings import METHODS, Config
from ucgr.envs import registry as tasks
from ucgr.envs.navix.registry import MAIN_TASKS
from ucgr.report import cells, stats
from ucgr.runs import files as rundir
from ucgr.runs import saved as saved_run

NAVIX_SET = "easy=hard"
HARDEST = "pointmaze-hardest"
NOT_RUN = "not run"   # a cell with no run at the defaults; in every table "—" is only a missing interval
FIXED = "/fixed"   # a Navix task's fixed-draw panel beside its random-layout one (task name + FIXED)


def _both(task, goal, es, x, ys):
    return [(task, goal, es, x, y) for y in ys]


# (name, the claim as the paper makes it, its comparisons (task, goal, evaluation set, X, Y))
CLAIMS = [
    ("(a) Fig. 2", "UCGR ahead of CRL and MEGA with sub-state goals (point-maze stand-in, Hardest)",
     _both(HARDEST, "substate", "easy", "ucgr", ("crl", "mega")) + _both(HARDEST, "substate", "hard", "ucgr",
                                                                         ("crl", "mega"))),
    ("(a) Fig. 2", "UCGR ahead of CRL and MEGA with sub-state goals (AntMaze-U, easy set)",
     _both("antmaze-u", "substate", "easy", "ucgr", ("crl", "mega"))),
    ("(b) Fig. 3", "with full-state goals only UCGR learns (AntMaze-U: UCGR ahead of CRL)",
     _both("antmaze-u", "full", "easy", "ucgr", ("crl",))),
    ("(c) Fig. 4", "Empty: CRL ahead of UCGR and MEGA", _both("navix-empty", "substate", NAVIX_SET, "crl",
                                                              ("ucgr", "mega"))),
] + [(f"(c) Fig. 4, {where}", claim, _both(task + panel, "substate", NAVIX_SET, "ucgr", ys))
     for panel, where in (("", "layouts drawn"), (FIXED, "one fixed draw"))
     for claim, task, ys in (("FourRooms: UCGR ahead of CRL", "navix-fourrooms", ("crl",)),
                             ("DoorKey: UCGR ahead of CRL", "navix-doorkey", ("crl",)),
                             ("KeyCorridor S3R2: UCGR ahead of CRL and MEGA", "navix-keycorridor-s3r2", ("crl", "mega")),
                             ("KeyCorridor S3R3: UCGR ahead of CRL and MEGA", "navix-keycorridor-s3r3", ("crl", "mega")))]
# Not the paper's: does MinLSE's choice of goal beat a uniform achieved goal (the control)?
CONTROL = [("control, layouts drawn", "MinLSE's choice ahead of a uniform achieved goal",
            [(t, "substate", NAVIX_SET, "ucgr", "achieved") for t in MAIN_TASKS if t != "navix-empty"]),
           ("control, one map", "MinLSE's choice ahead of a uniform achieved goal",
            [(t + ("" if t == "navix-empty" else FIXED), "substate", NAVIX_SET, "ucgr", "achieved") for t in MAIN_TASKS]
            + [(HARDEST, "substate", es, "ucgr", "achieved") for es in ("easy", "hard")])]


def panel_task(settings: dict) -> str:
    """The task a run counts for: its name, with ``FIXED`` appended for a Navix task whose reset draws
    layouts but that trained on one fixed draw (``navix_layouts=fixed``): another panel, not an
    off-default run. Empty, one map under both settings, has one panel."""
    env = settings["env"]
    spec = tasks.find(env)
    fixed = spec is not None and spec.drawn_layouts and settings.get("navix_layouts") == "fixed"
    return env + FIXED if fixed else env


def off_defaults(cell: Path) -> dict:
    """The settings a run folder trained with that differ from today's defaults for its task, method
    and layouts panel (``panel_task``): {name: (run's, today's)}, both resolved
    (``saved_run.effective_settings``); settings that say how a run is measured, and another method's
    own settings, are ignored."""
    mine = saved_run.effective_settings(rundir.read_config(cell))
    env, method = mine["env"], mine["method"]
    panel = {"navix_layouts": mine["navix_layouts"]} if mine.get("navix_layouts") else {}
    today = resolve(Config(env=env, goal=mine["goal"], method=method, **panel),
                           tasks.is_discrete(env)).to_dict()
    skip = saved_run.MEASUREMENT | {"steps", "desired", "maze"}
    own = {m + "_" for m in METHODS if m != method}
    return {k: (v, today[k]) for k, v in mine.items()
            if k not in skip and not any(k.startswith(o) for o in own) and v != today[k]}


def finals(folders, by: str | tuple | None = None) -> dict:
    """{(task, goal, evaluation set, method): {"values", "steps", "seeds"}}: each seed's final success
    from the run folders (pooled over disjoint seeds), at today's defaults. With ``by`` (a setting, or
    a tuple of them), runs may differ from the defaults in those settings alone: {their values (a
    tuple): such a dict}; a run at an earlier default is then a row of its own.
    crl is its cell trained on the set it is compared on."""
    runs = cells.find_runs(folders)
    if by is None:
        return _finals([r for r in runs if not off_defaults(r.path)])
    by = (by,) if isinstance(by, str) else tuple(by)
    groups = {}
    for r in runs:
        if set(off_defaults(r.path)) <= set(by):
            mine = saved_run.effective_settings(rundir.read_config(r.path))
            groups.setdefault(tuple(mine[b] for b in by), []).append(r)
    return {value: _finals(group) for value, group in groups.items()}


def _finals(runs) -> dict:
    """``finals`` of runs already chosen: one cell per panel and method, or an error."""
    by_panel = {}
    for r in runs:
        by_panel.setdefault(panel_task(saved_run.effective_settings(rundir.read_config(r.path))), []).append(r)
    out = {}
    for panel, row in [(p, row) for p, group in by_panel.items() for row in cells.final_metrics(group)]:
        key = (row["task"] + panel[len(row["task"]):], row["goal"], row["eval_set"], row["method"])
        if key in out:
            raise ValueError(f"two runs at the defaults for {key}: {out[key]['run']} and {row['run']}")
        out[key] = {"values": cells.success_values(row), "steps": int(row["env_steps"]), "seeds": int(row["seeds"]),
                    "run": row["run"], "episodes": row.get("eval_episodes")}
    return out


def compare(a: dict, b: dict) -> dict:
    """``stats.comparison`` of two cells of ``finals``, their seeds within the coarser cell's
    evaluation resolution (``stats.tie_of`` their evaluation episodes) counted as ties."""
    return stats.comparison(a["values"], b["values"], tie=stats.tie_of(a.get("episodes"), b.get("episodes")))


def judge(data: dict, comparisons) -> list[dict]:
    """Each comparison's P(X > Y), interval and verdict (None where a cell has no data)."""
    out = []
    for task, goal, es, x, y in comparisons:
        a, b = data.get((task, goal, es, x)), data.get((task, goal, es, y))
        c = {"task": task, "goal": goal, "eval_set": es, "x": x, "y": y}
        if a is None or b is None:
            out.append({**c, "verdict": None})
            continue
        out.append({**c, **compare(a, b), "seeds": (a["seeds"], b["seeds"]),
                    "steps": a["steps"]})
    return out


CLAIM_RULE = ("a claim is *reproduced* where every one of its comparisons is, *mixed* where some are reproduced "
              "and some contradicted, *contradicted* where one is and none is reproduced, "
              f"*{stats.FEW}* where a comparison lacks seeds and none is contradicted, *not separated* otherwise")


def combine(verdicts) -> str | None:
    """A claim's verdict from its comparisons' (None: a cell not run), as ``CLAIM_RULE`` says."""
    if any(v is None for v in verdicts):
        return None
    if "reproduced" in verdicts and "contradicted" in verdicts:
        return "mixed"
    if all(v == "reproduced" for v in verdicts):
        return "reproduced"
    if "contradicted" in verdicts:
        return "contradicted"
    return stats.FEW if stats.FEW in verdicts else "not separated"


def _steps(n: int) -> str:
    return f"{n / 1e6:.1f}M" if n >= 1e6 else f"{n / 1e3:.0f}k"


def claims_table(folders, claims=None) -> str:
    """The claims' table: a row per comparison, the claim's verdict on its first row; under it, the
    rules the verdicts follow."""
    data = finals(folders)
    md = ["| claim | comparison | set | steps per seed | seeds (X, Y) | P(X > Y) [95% CI] | p: X above Y / Y above X "
          "| verdict |", "|---|---|---|---|---|---|---|---|"]
    for name, text, comps in (claims or CLAIMS + CONTROL):
        judged = judge(data, comps)
        verdict = combine([j["verdict"] for j in judged])
        for i, j in enumerate(judged):
            head = f"{name}: {text}" if i == 0 else ""
            task = j["task"].replace("navix-", "")
            if j["verdict"] is None:
                row = ["", "", NOT_RUN, ""]
            else:
                row = [_steps(j["steps"]), f"{j['seeds'][0]}, {j['seeds'][1]}",
                       f"{_poi_text(j)} ({j['verdict']})",
                       stats.p_text(j)]
            es = "one" if j["eval_set"] == NAVIX_SET else j["eval_set"]
            md.append(f"| {head} | {task}: {j['x']} > {j['y']} | {es} | " + " | ".join(row) + " | "
                      + (f"**{verdict or NOT_RUN}**" if i == 0 else "") + " |")
    md += ["", f"P(X > Y): a seed of X against one of Y, ties half, with its 95% bootstrap interval "
               f"({stats.REPS:,} resamples); p: the one-sided Mann–Whitney permutation p-values of X above Y and of "
               f"Y above X (exact: every split of the pooled seeds; MC: {stats.PERMUTATIONS:,} seeded random splits). "
               f"Rule: {stats.RULE}; {CLAIM_RULE}."]
    return "\n".join(md)


METHOD_COLUMNS = ("ucgr", "mega", "achieved", "crl")


def summary_table(folders, by: str | tuple | None = None) -> str:
    """Final success per task (IQM and its 95% interval over seeds) of each method at today's
    defaults, "—" for the interval of a cell under ``stats.MIN_SEEDS`` seeds, "not run" for a cell with
    no run; bold only where a method
    beats every other of its row (each comparison "reproduced" by ``stats.verdict``'s rule). With
    ``by`` (a setting, or a tuple of them), a row per task and value of those settings, and a column
    judging Fig. 4's comparison there, ``ucgr`` against ``crl``."""
    by = () if by is None else (by,) if isinstance(by, str) else tuple(by)
    groups = {(): finals(folders)} if not by else finals(folders, by)
    panels = dict.fromkeys((t, g, es) for data in groups.values() for (t, g, es, _) in data)
    rows = [(*p, v) for p in panels for v in sorted(groups, key=str) if any(k[:3] == p for k in groups[v])]
    shown = [i for i, b in enumerate(by) if b != "steps"]   # the label says the steps
    head = ["task, set (steps per seed)", *(by[i] for i in shown), *METHOD_COLUMNS, *(("ucgr > crl",) if by else ())]
    md = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for task, goal, es, value in rows:
        here = {m: groups[value][(task, goal, es, m)] for m in METHOD_COLUMNS if (task, goal, es, m) in groups[value]}
        row = []
        for m in METHOD_COLUMNS:
            if m not in here:
                row.append(NOT_RUN)
                continue
            v = here[m]["values"]
            lo, hi = stats.bootstrap_ci(v)
            others = [o for o in here if o != m]
            best = others and all(compare(here[m], here[o])["verdict"] == "reproduced" for o in others)
            iqm = f"{stats.iqm(v):.2f}"
            row.append(f"{'**' + iqm + '**' if best else iqm} {stats.interval(lo, hi, len(v))} ({len(v)})")
        if by:
            row.append(_judged(here, "ucgr", "crl"))
        steps = {here[m]["steps"] for m in here}
        label = f"{task}" + (f", {goal}, {es}" if es != NAVIX_SET else "")
        lead = [f"{label} ({'/'.join(_steps(s) for s in sorted(steps))})", *(str(value[i]) for i in shown)]
        md.append("| " + " | ".join(lead + row) + " |")
    return "\n".join(md)


def _judged(here: dict, x: str, y: str) -> str:
    """P(X > Y) with its interval, the two one-sided p-values and the verdict, or "not run" where a
    cell is missing."""
    if x not in here or y not in here:
        return NOT_RUN
    c = compare(here[x], here[y])
    return f"{_poi_text(c)}, p {stats.p_text(c)}: {c['verdict']}"


def _poi_text(c: dict) -> str:
    """A comparison's P(X > Y) and its interval ("—" under ``stats.MIN_SEEDS`` seeds a cell)."""
    return f"{c['poi']:.2f} {stats.interval(c['poi_lo'], c['poi_hi'], *c['n'])}"


def correlation_table(folders) -> str:
    """What a curriculum's score tracks, at the last evaluation: the rank correlation of its
    candidates' scores with their cells' visits and with their shortest-path distance from the start,
    mean [min, max] over seeds, per task and configuration (ucgr, its start rows, mega)."""
    md = ["| task | method | settings | seeds | score vs visits | score vs distance from the start |",
          "|---|---|---|---|---|---|"]
    runs = [r for r in cells.find_runs(folders) if r.method in ("ucgr", "mega")]
    runs.sort(key=lambda r: (cells.task_rank().get(r.env, 99), r.env, r.method))
    for r in runs:
        last = max(row["eval"] for row in r.rows)
        fin = [row for row in r.rows if row["eval"] == last]
        off = off_defaults(r.path)
        setting = ", ".join(f"{k}={v[0]}" for k, v in sorted(off.items())) or "defaults"

        def spread(key):
            v = np.array([row.get(key, np.nan) for row in fin], float)
            v = v[np.isfinite(v)]
            return f"{v.mean():+.2f} [{v.min():+.2f}, {v.max():+.2f}]" if len(v) else "n/a"

        md.append(f"| {r.env.replace('navix-', '')} | {r.method} | {setting} | {len(fin)} | "
                  f"{spread('curriculum/score_visits_corr')} | {spread('curriculum/score_start_dist_corr')} |")
    return "\n".join(md)

"""The docs' tables from committed run folders (metrics.csv, config.json): ``ucgr table``.

    ucgr table runs DIR ...        # a row per run folder (a run, or a sweep of them)
    ucgr table collect SWEEP DEST  # a sweep's small files, for the docs
    ucgr table update docs/results.md     # every marked table of a page regenerated
    ucgr table final CSV ...       # ucgr plot's final.csv files, a row per task
    ucgr table summary DIR ...     # the README's table (IQM and interval per method, ucgr.report.verdicts)
    ucgr table claims DIR ...      # the paper's claims and their verdicts (ucgr.report.verdicts)
    ucgr table corr DIR ...        # what the curricula's scores track
    ucgr table file benchmarks/data/cell-sizes.txt   # a benchmark's committed table, verbatim

One row per run folder (a sweep cell: its seeds together): the settings that differ between the
rows, final success (mean ± std over seeds), how many seeds reached 0.5, the mean env steps to a
first evaluation at 0.5 (over the seeds that got there), and the frontier diagnostics at the last
evaluation, averaged over seeds: at_goal_share, commanded_reached, eval_goal_found (share of
buffer states at the evaluation goal), the seeds that ever achieved the evaluation goal, MinLSE's
/ the KDE's score_visits_corr and the commanded goals' mean distance from the start.
"""

from __future__ import annotations

import csv
import json
import re
import shutil
from dataclasses import fields
from pathlib import Path

import numpy as np

from ucgr.config.settings import Config
from ucgr.report import verdicts
from ucgr.runs import saved as saved_run

# The settings a row of ``table`` may show as a column (only those that differ between its rows).
SETTING_COLUMNS = ("on_reach", "stagger", "infonce", "gamma", "mega_q_adaptive", "ucgr_subset", "ucgr_candidates",
            "updates_per_round", "navix_layouts", "navix_obs", "navix_goal", "navix_goal_input")


def _rows(cell: Path):
    with open(cell / "metrics.csv") as f:
        return [{k: (float(v) if v not in ("", "nan") else float("nan")) for k, v in r.items()}
                for r in csv.DictReader(f)]


def cell_line(cell: Path, threshold: float = 0.5) -> dict:
    cfg = json.loads((cell / "config.json").read_text())
    settings = cfg.get("settings", cfg)
    rows = _rows(cell)
    seeds = sorted({int(r["seed"]) for r in rows})
    last = max(r["eval"] for r in rows)
    fin = [r for r in rows if r["eval"] == last]
    succ = np.array([r["easy/success"] for r in fin])
    first = []
    for s in seeds:
        hit = [r["env_steps"] for r in rows if int(r["seed"]) == s and r["easy/success"] >= threshold]
        if hit:
            first.append(min(hit))
    def mean(k):
        v = np.array([r.get(k, np.nan) for r in fin], float)
        return float(np.mean(v[np.isfinite(v)])) if np.isfinite(v).any() else float("nan")
    ever = sum(r.get("curriculum/eval_goals_ever_easy", 0.0) > 0 for r in fin)
    method = settings["method"] + ("-hard" if settings.get("desired") == "hard" else "")   # crl's hard-set cell
    out = {"task": settings["env"].replace("navix-", ""), "method": method}

    resolved = saved_run.effective_settings({**settings, "resolved": cfg.get("resolved")})
    for k in SETTING_COLUMNS:
        # A strategy's own setting is blank on the other methods' rows (it does not act there).
        own = k.split("_")[0]
        out[k] = None if own in ("ucgr", "mega") and own != settings["method"] else resolved.get(k)
    summary = cell / "summary.json"
    wall = json.loads(summary.read_text()).get("wall_time") if summary.is_file() else None
    out.update({
        "seeds": len(seeds), "steps": int(fin[0]["env_steps"]),
        # the run's wall minutes, compilation included (success per minute is how defaults are judged)
        "minutes": f"{wall / 60:.0f}" if wall is not None else "unfinished",
        "success": f"{succ.mean():.2f} ± {succ.std():.2f}",
        f"≥{threshold}": f"{int((succ >= threshold).sum())}/{len(seeds)}",
        "steps to 0.5": f"{np.mean(first) / 1e3:.0f}k ({len(first)})" if first else "never",
        "at_goal": f"{mean('curriculum/at_goal_share'):.2f}",
        "reached": f"{mean('curriculum/commanded_reached'):.2f}",
        "goal_found": f"{mean('curriculum/eval_goal_found_easy'):.3f}",
        "found ever": f"{ever}/{len(seeds)}",
        "corr": "n/a" if np.isnan(mean("curriculum/score_visits_corr")) else f"{mean('curriculum/score_visits_corr'):+.2f}",
        "cmd dist": f"{mean('curriculum/goal_dist_mean'):.1f}",
    })
    return out


def table(folders) -> str:
    # a folder is a run (its own metrics.csv) or a sweep of them
    cells = [p.parent for f in folders for p in
             ([Path(f) / "metrics.csv"] if (Path(f) / "metrics.csv").is_file() else sorted(Path(f).glob("*/metrics.csv")))]
    # by task and method, each in the order of the folders given
    lines = sorted((cell_line(c) for c in cells), key=lambda line: (line["task"], line["method"]))
    if not lines:
        return ""
    # settings every row shares are left out
    keys = [k for k in lines[0]
            if k not in SETTING_COLUMNS or len({str(line[k]) for line in lines if line[k] is not None}) > 1]
    md = ["| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
    md += ["| " + " | ".join("" if line[k] is None else str(line[k]) for k in keys) + " |" for line in lines]
    return "\n".join(md)


def final_csv_table(files) -> str:
    """One row per task and goal space of ``ucgr plot``'s final.csv files: each method's final success
    (mean over seeds) on the easy / hard set; crl is its cell trained on that set."""
    rows = []
    for f in files:
        with open(f) as fh:
            rows += list(csv.DictReader(fh))
    for r in rows:   # the settings that tell cells apart (plot's column, without what they resolved to)
        r["set"] = r.get("settings", "").split("resolved=")[0].strip(" ,")
    # a row per task, goal space, settings and budget (two runs of one task at 1M and 5M are two rows);
    # budgets within 5% are one (a 5M run evaluated 10 or 20 times ends at 4.98M or 4.94M)
    budgets = {}
    for r in rows:
        group = budgets.setdefault((r["task"], r["goal"], r["set"]), [])
        r["budget"] = next((b for b in group if abs(int(r["env_steps"]) - b) <= 0.05 * b), int(r["env_steps"]))
        if r["budget"] not in group:
            group.append(r["budget"])
    order = list(dict.fromkeys((r["task"], r["goal"], r["set"], r["budget"]) for r in rows))
    shown = any(k[2] for k in order)
    md = ["| task | goals |" + (" settings |" if shown else "") + " steps per seed | seeds | ucgr | mega | crl |",
          "|---|---|" + ("---|" if shown else "") + "---|---|---|---|---|"]
    for task, goal, setting, steps in order:
        mine = [r for r in rows if (r["task"], r["goal"], r["set"], r["budget"]) == (task, goal, setting, steps)]
        spans = sorted({int(r["env_steps"]) for r in mine})
        span = f"{spans[0]:,}" + (f"–{spans[-1]:,}" if len(spans) > 1 else "")
        sets = list(dict.fromkeys(r["eval_set"] for r in mine))
        cells = []
        for m in ("ucgr", "mega", "crl"):
            vals = []
            for es in sets:
                hit = [r for r in mine if r["method"] == m and r["eval_set"] == es and
                       not (m == "crl" and es in ("easy", "hard") and r["run"].endswith("crl-" + ({"easy", "hard"} - {es}).pop()))]
                vals.append(f"{float(hit[0]['success_mean']):.2f}" if hit else verdicts.NOT_RUN)
            cells.append(" / ".join(vals))
        md.append(f"| {task} | {goal} |" + (f" {setting or 'defaults'} |" if shown else "") +
                  f" {span} | {mine[0]['seeds']} | " + " | ".join(cells) + " |")
    return "\n".join(md)


def _make(args, root=Path(".")):
    """The table a marker's arguments name, in either form ``ucgr table`` takes: a mode (``summary
    DIR``) or its flag (``--summary DIR``); folders alone are ``runs``. A path that does not exist is
    an error: a mistyped marker must not regenerate as an empty or a different table."""
    mode, rest = ("runs", list(args))
    if args and args[0].lstrip("-") in _MODES:
        mode, rest = args[0].lstrip("-"), list(args[1:])
    by = None
    if mode == "summary" and rest[:1] == ["--by"]:   # a row per value of these settings
        by, rest = tuple(rest[1].split(",")), rest[2:]
    paths = [root / a for a in rest]
    missing = [str(p) for p in paths if not p.exists()]
    if missing or not paths:
        raise FileNotFoundError(f"ucgr table {' '.join(args)}: no such path: {', '.join(missing) or '(none given)'}")
    if mode == "file":   # a committed benchmark's table, as its script wrote it
        return paths[0].read_text().rstrip("\n")
    if mode == "summary":
        return verdicts.summary_table(paths, by=by)
    return _MAKERS[mode](paths)


# ucgr table's modes that print a table: these four from their paths alone, file and summary above
_MAKERS = {"runs": table, "final": final_csv_table, "claims": verdicts.claims_table,
           "corr": verdicts.correlation_table}
_MODES = {*_MAKERS, "file", "summary"}


def collect(src, dst):
    """Copy each finished cell's small files (metrics, config, summary, last curriculum frame) from a
    sweep folder into ``dst`` (the data the docs' tables and figures are made from)."""
    for done in sorted(Path(src).glob("*/summary.json")):
        cell = done.parent
        out = Path(dst) / cell.name
        out.mkdir(parents=True, exist_ok=True)
        for name in ("metrics.csv", "metrics.jsonl", "config.json", "summary.json"):
            shutil.copy2(cell / name, out / name)
        frames = sorted((cell / "curriculum").glob("eval_*.png"))
        if frames:
            shutil.copy2(frames[-1], out / "last_frame.png")


MARKED = r"(<!-- table: ucgr table ([^>]*?) -->\n)(.*?)(<!-- end table -->)"


def update(page, root=Path(".")):
    """Regenerate every table of ``page`` between its marker comments (see tests/test_docs.py)."""
    page = Path(page)
    text = re.sub(MARKED, lambda m: m.group(1) + _make(m.group(2).split(), root) + "\n" + m.group(4),
                  page.read_text(), flags=re.S)
    page.write_text(text)


def settings_markdown() -> str:
    """The README's settings table, generated from the dataclass so the two cannot drift."""
    lines = ["| flag | default | meaning |", "|---|---|---|"]
    for f in fields(Config):
        flag = "--" + f.name.replace("_", "-")
        d = f.default
        d = "task default" if (f.name == "episode_length" and d == 0) else ("—" if d is None else d)
        extra = f" ({', '.join(f.metadata['choices'])})" if f.metadata["choices"] else ""
        lines.append(f"| `{flag}` | `{d}` | {f.metadata['help']}{extra} |")
    return "\n".join(lines)

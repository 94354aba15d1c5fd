"""What a saved run means today: the settings config.json records, those an older run predates (at
the value it ran with), every setting it effectively trained with, and the resume rule (which
changes a resumed run may take). The files themselves are named and read in :mod:`ucgr.runs.files`.
"""

from __future__ import annotations

import json
from pathlib import Path

from ucgr.config.checks import from_dict, validate
from ucgr.config.defaults import ACTION_SPACE_DEFAULTS, FAMILY_DEFAULTS, LAYOUT_DEFAULTS, resolve
from ucgr.config.settings import EVAL_SETS, SETTINGS, Config
from ucgr.envs import registry as _tasks
from ucgr.envs.spec import NAVIX_LAYOUTS
from ucgr.errors import ConfigError, closest
from ucgr.runs.files import CONFIG, read_run

# Settings that say where a run is written and how it is measured or logged, not what it trains: runs
# that differ only in them are one configuration in a figure or a table.
MEASUREMENT = frozenset({"seed", "run_dir", "num_evals", "eval_episodes", "checkpoint_every", "keep_checkpoints",
                         "log", "devices"})


def resolved_summary(cfg: Config) -> dict:
    """What a run's config.json records beside the settings: every task-dependent setting's value for
    this run (``cfg`` resolved) and the update ratio."""
    out = {name: getattr(cfg, name) for name in (*ACTION_SPACE_DEFAULTS, *FAMILY_DEFAULTS, *LAYOUT_DEFAULTS)}
    out["env_steps_per_update"] = cfg.steps_per_round / cfg.updates_per_round
    return out


def save_config(run_dir, cfg: Config, seeds, resolved_cfg: Config, resume: bool = False) -> tuple[dict, dict | None]:
    """``config.json``: the settings, the seeds and the ``resolved`` block (``resolved_summary``
    of ``resolved_cfg``), written for a new run, or on a resume where a setting changed (it then says
    what the run goes on with). Returns (resolved block, changed settings: None for a new run)."""
    resolved = resolved_summary(resolved_cfg)
    changed = changed_settings(run_dir, cfg) if resume else None
    if not resume or changed:
        (Path(run_dir) / CONFIG).write_text(json.dumps({**cfg.to_dict(), "seeds": list(seeds), "resolved": resolved},
                                                       indent=2) + "\n")
    return resolved, changed


# Settings whose default for discrete (Navix) tasks changed what a run does when they were added:
# a saved Navix run that predates one of them ran with this value, not with today's default.
PREDATED_DISCRETE = {"sa_encoder": "concat", "actor_random_goals": 0.0}
# Settings of Navix tasks whose first value was a behaviour kept since as a choice: a saved Navix run
# without the key ran with this value (one fixed layout), not with today's default.
PREDATED_NAVIX = {"navix_layouts": "fixed"}
# Drawn-map defaults that changed: a Navix run on drawn layouts that left the setting unset, and whose
# ``resolved`` block does not record the value it ran with, ran with this one (today: ``view``).
DRAWN_BEFORE = {"navix_obs": "onehot"}

# Settings that older runs saved and ucgr no longer has (MEGA's shared pool).
RETIRED = ("mega_pool",)


def with_defaults(saved: dict) -> dict:
    """A run's saved settings with the ones it predates (added to ucgr later) at the value it ran
    with: their defaults, except ``PREDATED_DISCRETE`` for runs of a discrete-action task and
    ``PREDATED_NAVIX`` for runs of a Navix task; and, for a Navix run on drawn layouts, the unset
    ``DRAWN_BEFORE`` settings its ``resolved`` block does not record, at their value then. The
    block itself is no setting and is left out."""
    out = {**Config().to_dict(), **saved}
    out.pop("resolved", None)
    env = str(saved.get("env", ""))
    if _tasks.is_discrete(env):
        out.update({k: v for k, v in PREDATED_DISCRETE.items() if k not in saved})
    if _tasks.family(env) == "navix":
        out.update({k: v for k, v in PREDATED_NAVIX.items() if k not in saved})
        recorded = saved.get("resolved") or {}
        spec = _tasks.find(env)
        drawn = spec is not None and spec.drawn_layouts and (out["navix_layouts"] or NAVIX_LAYOUTS[0]) == "random"
        if drawn:
            out.update({k: v for k, v in DRAWN_BEFORE.items() if out.get(k) is None and k not in recorded})
    return out


def saved_config(saved: dict) -> Config:
    """The Config of a run directory's ``config.json`` contents (its ``seeds`` and retired entries
    left out)."""
    return from_dict({k: v for k, v in with_defaults(saved).items() if k != "seeds" and k not in RETIRED})


def effective_settings(saved: dict) -> dict:
    """Every setting a run trained with, from ``config.json``'s contents: the ones it predates at the
    value it ran with (``with_defaults``) and each one left unset at its value for the run's task,
    from the run's own ``resolved`` block where it has one, else as ucgr resolves it today. Runs that
    differ only in how a value was given (unset or set to its default) compare equal."""
    saved = {k: v for k, v in saved.items() if k != "seeds"}
    recorded = saved.get("resolved") or {}
    full = with_defaults(saved)
    try:
        today = resolve(saved_config(saved), _tasks.is_discrete(str(saved.get("env", "")))).to_dict()
    except ConfigError:   # a setting this build does not know: the saved values as they are
        today = {}
    return {k: (recorded.get(k, today.get(k)) if v is None else v) for k, v in full.items()}


def changed_settings(run_dir, cfg: Config) -> dict:
    """Settings of ``cfg`` that differ from the run's saved config.json: {name: [saved, now]}."""
    got = read_run(run_dir)
    if got is None:
        return {}
    saved = with_defaults(got[0])
    now = json.loads(json.dumps(cfg.to_dict()))   # as config.json holds it (lists, not tuples)
    return {k: [saved.get(k), v] for k, v in now.items() if k != "run_dir" and saved.get(k) != v}


def resume_settings(run_dir, asked: dict | None, typed: set, allowed: set):
    """(Config, seeds) to resume ``run_dir`` with: its saved settings, and of the ``typed`` settings
    whose value in ``asked`` (what the user asked for now) differs from the saved one, only those in
    ``allowed``; any other change is a one-line ConfigError."""
    got = read_run(run_dir)
    if got is None:
        raise ConfigError(f"cannot resume: no config.json in {run_dir}")
    saved, seeds = got
    base = saved_config(saved)
    asked = asked if asked is not None else base.to_dict()
    for a in allowed:
        if a not in SETTINGS:
            raise ConfigError(f"--allow-change: unknown setting '{a}'{closest(a, SETTINGS)}")
    changes = {k: asked[k] for k in typed if k in SETTINGS and asked[k] != saved.get(k) and k != "run_dir"}
    refused = sorted(set(changes) - allowed)
    if refused:
        k = refused[0]
        raise ConfigError(f"cannot resume with a changed configuration: {k} was {saved.get(k)!r}, now "
                          f"{changes[k]!r}; pass --allow-change {','.join(refused)} to allow it")
    return validate(base.replace(**changes, run_dir=str(run_dir))), seeds


def same_run(run_dir, cfg: Config, seeds) -> bool:
    """Whether ``run_dir`` holds a run of ``cfg`` (its folder aside) with these seeds."""
    got = read_run(run_dir)
    if got is None:
        return False
    saved, saved_seeds = got
    want = {**cfg.to_dict(), "run_dir": None}
    return {**with_defaults(saved), "run_dir": None} == want and saved_seeds == list(seeds)


# ------------------------------------------------------------------------------------------------
# Which evaluation sets a run is compared on

def compared_sets(env: str, method: str, desired: str, same_sets: bool | None = None) -> tuple:
    """The evaluation sets a run is compared on: one where the task's easy and hard sets are one set
    (``same_sets``; default: the task's spec says so), ``crl`` only on the set it trained on, the
    other methods on both."""
    if same_sets is None:
        same_sets = _tasks.same_eval_sets(env)
    if same_sets:
        return ("easy",)
    return (desired,) if method == "crl" else tuple(EVAL_SETS)


__all__ = ["MEASUREMENT", "resolved_summary", "save_config", "PREDATED_DISCRETE", "PREDATED_NAVIX", "RETIRED",
           "with_defaults", "saved_config", "effective_settings", "changed_settings", "resume_settings", "same_run",
           "compared_sets"]

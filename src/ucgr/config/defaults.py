"""The defaults that depend on the task: on its action space, its family, and whether its layouts are
drawn; ``resolve`` fills them into a copy of a Config (a run's ``config.json`` keeps what the user set).
"""

from __future__ import annotations

import weakref

from ucgr.envs import registry as _tasks
from ucgr.envs.spec import NAVIX_LAYOUT_DEFAULTS, TaskOptions

# Settings whose default (None) depends on the task's action space: (continuous, discrete).
ACTION_SPACE_DEFAULTS = {
    "gamma": (0.99, 0.9),
    "infonce": ("forward", "symmetric"),
    "hidden": (256, 128),
    "critic_lr": (3e-4, 1e-3),
    "actor_lr": (3e-4, 1e-3),
    "sa_encoder": ("concat", "heads"),
    "actor_random_goals": (0.0, 0.5),
    "explore_eps": (0.0, 0.2),
    "alpha_init": (1.0, 0.05),
    "actor_logit_cap": (None, 4.0),
    # A deterministic gridworld with one fixed layout makes every greedy evaluation episode the same, so
    # greedy success is 0 or 1; sampled actions make it the paper's proportion over parallel agents.
    "eval_policy": ("greedy", "sample"),
}

# Settings whose default (None) depends on the task family: each task's spec holds it (ucgr.envs.registry).
# The update ratio is chosen per family by measured time to success on the CPU (README).
FAMILY_DEFAULTS = {
    "updates_per_round": {fam: spec.updates_per_round for fam, spec in _tasks.families().items()},
    "num_envs": {fam: spec.num_envs for fam, spec in _tasks.families().items()},
    "on_reach": {fam: spec.on_reach for fam, spec in _tasks.families().items()},
    "ucgr_subset": {fam: spec.ucgr_subset for fam, spec in _tasks.families().items()},
}
# Settings whose default (None) depends on the task and whether its layouts are drawn (TaskOptions.for_task).
LAYOUT_DEFAULTS = ("navix_layouts", *NAVIX_LAYOUT_DEFAULTS)
# JaxGCRL's CRL, the paper's backbone: about one update of batch 256 per 16 environment steps.
PAPER_STEPS_PER_UPDATE = 16
# Configs that resolve returned: each is resolved once per run and the result passed down (a value
# equal to one returned is that result).
_RESOLVED: weakref.WeakSet = weakref.WeakSet()


def paper_updates_per_round(steps_per_round: int) -> int:
    """The updates per round that give the paper's ratio for rounds of ``steps_per_round`` env steps."""
    return max(1, steps_per_round // PAPER_STEPS_PER_UPDATE)


def family(env: str) -> str:
    """The task's family (its spec's; the part of the name before '-' for a name the registry lacks)."""
    return _tasks.family(env)


def family_default(name: str, env: str):
    """Setting ``name``'s default for task ``env``: its spec's."""
    spec = _tasks.find(env)
    if spec is not None:
        return getattr(spec, name)
    # A task the registry does not know (validation names it): the spec's own default meanwhile.
    return FAMILY_DEFAULTS[name].get(_tasks.family(env), _tasks.TaskSpec.__dataclass_fields__[name].default)


def for_actions(cfg, name: str, discrete: bool):
    """The value of setting ``name`` for a task with discrete or continuous actions: the one set,
    else ``ACTION_SPACE_DEFAULTS``."""
    v = getattr(cfg, name)
    return v if v is not None else ACTION_SPACE_DEFAULTS[name][int(bool(discrete))]


def resolve(cfg, discrete: bool):
    """``cfg`` with every setting of ``ACTION_SPACE_DEFAULTS`` left unset given its value for this
    action space (and those of ``FAMILY_DEFAULTS`` and ``LAYOUT_DEFAULTS`` for its task). The trainer
    and the learner work on the resolved copy; a run's ``config.json`` keeps what the user set."""
    kw = {name: for_actions(cfg, name, discrete) for name in ACTION_SPACE_DEFAULTS}
    for name, by_family in FAMILY_DEFAULTS.items():
        if getattr(cfg, name) is None:
            kw[name] = family_default(name, cfg.env)
    if cfg.ucgr_subset is None:   # the family's subset, at most the batch it is drawn from
        kw["ucgr_subset"] = min(kw["ucgr_subset"], cfg.batch_size)
    spec = _tasks.find(cfg.env)
    if spec is not None:
        opts = TaskOptions.of(cfg).for_task(spec, cfg.goal)
        kw |= {name: getattr(opts, name) for name in LAYOUT_DEFAULTS if getattr(cfg, name) is None}
    out = cfg.replace(**kw)
    _RESOLVED.add(out)
    return out


def resolved(cfg, discrete: bool):
    """``cfg`` resolved: as it is where ``resolve`` returned it already, else through ``resolve``."""
    return cfg if cfg in _RESOLVED else resolve(cfg, discrete)


def ratio_text(cfg) -> str:
    """'256 updates per round of 256 envs x 16 steps: 1 update per 16 env steps' (``cfg`` resolved)."""
    return (f"{cfg.updates_per_round} updates per round of {cfg.n_envs} envs x {cfg.unroll_length} steps: "
            f"1 update per {cfg.steps_per_round / cfg.updates_per_round:g} env steps")


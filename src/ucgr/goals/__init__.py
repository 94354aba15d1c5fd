"""Goal-selection strategies: one per module, one interface (``ucgr.goals.base``), and the factory."""

from ucgr.goals import achieved, crl, mega, ucgr
from ucgr.goals.base import GoalStrategy, RefreshContext, select

STRATEGIES = {"crl": crl.make, "ucgr": ucgr.make, "mega": mega.make, "achieved": achieved.make}


def make(cfg, task, learner) -> GoalStrategy:
    """The strategy of ``cfg.method`` (``cfg`` resolved for the task: e.g. its ucgr_subset)."""
    from ucgr.config import resolved

    return STRATEGIES[cfg.method](resolved(cfg, task.discrete), task, learner)


__all__ = ["GoalStrategy", "RefreshContext", "make", "select", "STRATEGIES"]

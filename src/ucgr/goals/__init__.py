"""Goal-selection strategies: one per module, named for its rule, one interface (``ucgr.goals.base``).

``STRATEGIES`` maps a method's name (``--method``) to its strategy: ``crl`` commands the task's
desired goals, ``ucgr`` MinLSE's least reachable achieved goal, ``mega`` the lowest KDE density,
``achieved`` a uniformly random achieved goal (the control).
"""

from ucgr.config.defaults import resolved
from ucgr.goals import achieved, desired, mega, minlse
from ucgr.goals.base import GoalStrategy, RefreshContext, select

STRATEGIES = {"crl": desired.make, "ucgr": minlse.make, "mega": mega.make, "achieved": achieved.make}


def make(cfg, task, learner) -> GoalStrategy:
    """The strategy of ``cfg.method`` (``cfg`` resolved for the task: e.g. its ucgr_subset)."""
    return STRATEGIES[cfg.method](resolved(cfg, task.discrete), task, learner)


__all__ = ["GoalStrategy", "RefreshContext", "make", "select", "STRATEGIES"]

"""Goal-selection strategies: one per module, one interface (``ucgr.goals.base``)."""

from ucgr.goals.base import GoalStrategy, RefreshContext, make, select

__all__ = ["GoalStrategy", "RefreshContext", "make", "select"]

"""Verdicts over seeds as the field now reports them (Agarwal et al., 2021, "Deep RL at the edge of
the statistical precipice"; the estimators of their ``rliable``, on numpy).

- ``iqm``: the interquartile mean, the mean of the middle half of the seeds (as
  ``scipy.stats.trim_mean(x, 0.25)``: ``floor(n / 4)`` cut from each end). Robust to the bimodal
  seeds of these tasks (a seed finds the goal and solves it, or never does) where the median
  jumps and the mean follows outliers.
- ``bootstrap_ci``: a 95% percentile bootstrap interval over seeds. Within one task the stratified
  bootstrap is the plain one; ``REPS`` resamples from a fixed generator, so a table regenerates
  to the same digits.
- ``prob_improvement``: P(X > Y) for a seed of method X against one of Y on the same task (ties
  count half), the Mann-Whitney U over n·m; its interval resamples both methods' seeds apart.
- ``verdict``: "reproduced" where that interval lies above 0.5, "contradicted" below, else
  "not separated"; and "not separated" wherever a cell has fewer than ``MIN_SEEDS`` seeds (with
  three bimodal seeds a bootstrap interval can be a point: it would separate anything).
"""

from __future__ import annotations

import numpy as np

REPS = 2000
LEVEL = 0.95
SEED = 0
MIN_SEEDS = 8
VERDICTS = ("reproduced", "contradicted", "not separated")


def _rows(x) -> np.ndarray:
    x = np.asarray(x, float)
    return x[None] if x.ndim == 1 else x


def iqm(x) -> np.ndarray | float:
    """Interquartile mean over the last axis (a float for one sample)."""
    a = np.sort(_rows(x), axis=-1)
    n = a.shape[-1]
    cut = int(0.25 * n)
    out = a[:, cut:n - cut].mean(axis=-1)
    return float(out[0]) if np.ndim(x) == 1 else out


def mean(x) -> np.ndarray | float:
    out = _rows(x).mean(axis=-1)
    return float(out[0]) if np.ndim(x) == 1 else out


ESTIMATORS = {"iqm": iqm, "mean": mean}


def _resample(x, rng, reps):
    x = np.asarray(x, float)
    return x[rng.integers(0, len(x), (reps, len(x)))]


def bootstrap_ci(x, estimator=iqm, reps: int = REPS, level: float = LEVEL, seed: int = SEED) -> tuple:
    """(low, high): the percentile bootstrap interval of ``estimator`` over the seeds ``x``."""
    x = np.asarray(x, float)
    if len(x) == 0:
        return float("nan"), float("nan")
    vals = estimator(_resample(x, np.random.default_rng(seed), reps))
    a = 100 * (1 - level) / 2
    return float(np.percentile(vals, a)), float(np.percentile(vals, 100 - a))


def prob_improvement(x, y) -> float:
    """P(X > Y) + P(X = Y) / 2 over every pair of a seed of ``x`` and one of ``y``."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    gt = (x[:, None] > y[None, :]).mean()
    eq = (x[:, None] == y[None, :]).mean()
    return float(gt + 0.5 * eq)


def poi_ci(x, y, reps: int = REPS, level: float = LEVEL, seed: int = SEED) -> tuple:
    """(low, high): the bootstrap interval of ``prob_improvement(x, y)``, each method's seeds
    resampled on their own."""
    rng = np.random.default_rng(seed)
    xs, ys = _resample(x, rng, reps), _resample(y, rng, reps)
    gt = (xs[:, :, None] > ys[:, None, :]).mean(axis=(1, 2))
    eq = (xs[:, :, None] == ys[:, None, :]).mean(axis=(1, 2))
    vals = gt + 0.5 * eq
    a = 100 * (1 - level) / 2
    return float(np.percentile(vals, a)), float(np.percentile(vals, 100 - a))


def verdict(low: float, high: float) -> str:
    """A claim "X beats Y" from the interval of P(X > Y)."""
    if low > 0.5:
        return "reproduced"
    if high < 0.5:
        return "contradicted"
    return "not separated"


def summary(x) -> dict:
    """One cell's final values over seeds: n, IQM and mean, each with its interval."""
    x = np.asarray(x, float)
    out = {"n": len(x)}
    for name, est in ESTIMATORS.items():
        lo, hi = bootstrap_ci(x, est)
        out.update({name: est(x), f"{name}_lo": lo, f"{name}_hi": hi})
    return out


def comparison(x, y) -> dict:
    """P(X > Y) with its interval and the verdict it gives (``few``: a cell below ``MIN_SEEDS``)."""
    lo, hi = poi_ci(x, y)
    few = min(len(x), len(y)) < MIN_SEEDS
    return {"poi": prob_improvement(x, y), "poi_lo": lo, "poi_hi": hi, "few": few,
            "verdict": "not separated" if few else verdict(lo, hi)}

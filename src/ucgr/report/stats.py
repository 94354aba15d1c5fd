"""Verdicts over seeds as the field now reports them (Agarwal et al., 2021, "Deep RL at the edge of
the statistical precipice"; the estimators of their ``rliable``, on numpy), with an exact test beside.

- ``iqm``: the interquartile mean, the mean of the middle half of the seeds (as
  ``scipy.stats.trim_mean(x, 0.25)``: ``floor(n / 4)`` cut from each end, so the mean itself for
  fewer than 4 seeds). Robust to the bimodal seeds of these tasks (a seed finds the goal and solves
  it, or never does) where the median jumps and the mean follows outliers.
- ``bootstrap_ci``: a 95% percentile bootstrap interval over seeds. Within one task the stratified
  bootstrap is the plain one; ``REPS`` (10,000) resamples from a fixed generator, so a table
  regenerates to the same digits.
- ``prob_improvement``: P(X > Y) for a seed of method X against one of Y on the same task (ties
  count half), the Mann-Whitney U over n·m; its interval (``poi_ci``) resamples both methods' seeds apart.
- ``resolution``: the smallest difference in success an evaluation of N episodes resolves. A seed's
  success is a fraction of N episodes; two seeds whose values differ by less than ``resolution(N)``
  are a tie in P(X > Y), its interval and the permutation test (their ``tie`` argument, ``tie_of``).
- ``permutation_p``: the one-sided Mann-Whitney permutation p-value of that U (ties half): every split
  of the pooled seeds into n and m enumerated where there are at most ``EXACT_MAX`` splits (8 against
  8: C(16, 8) = 12,870), else ``PERMUTATIONS`` seeded random ones (``permutation_method`` says which).
- ``verdict``: the label rule (its docstring states it; ``RULE`` is its sentence for a table's legend).

Why the test as well as the interval: against a cell whose seeds are all equal (eight zeros) the
bootstrap interval of P(X > Y) is the other cell's spread alone. 4 non-zero seeds of 10 against eight
zeros put it at [0.55, 0.85], above 0.5, where the permutation p is C(14, 6) / C(18, 10) = 0.069; 4 of
8 give p = C(12, 4) / C(16, 8) = 0.038, 3 of 8 give 0.10.

Why a tie below the resolution: a seed at 2 of 128 episodes against eight seeds at 0 of 128 is one
of the four non-zero seeds that give p = 0.038, yet an evaluation of 128 episodes that saw none
succeed bounds the rate only below 1 − 0.05^(1/128) = 0.023 (Clopper–Pearson, one-sided 95%; about
3/N, the "rule of three"), and 2/128 = 0.016 lies under that bound. ``resolution(N)`` is that
bound: a difference smaller than it is one the evaluation cannot tell from none, so it counts as a
tie (half), as an exact tie always did; 3 of 128 against 0 (0.0234 > 0.0231) still counts.
"""

from __future__ import annotations

from itertools import combinations
from math import comb

import numpy as np

REPS = 10_000            # bootstrap resamples of every interval
LEVEL = 0.95
ALPHA = 0.05             # the one-sided permutation test's level
SEED = 0
MIN_SEEDS = 8            # a cell's seeds below which no interval is printed and no verdict drawn
EXACT_MAX = 100_000      # splits enumerated exactly up to this count, else Monte Carlo
PERMUTATIONS = 10_000    # random splits of the Monte-Carlo test
RESOLUTION_LEVEL = 0.95  # the confidence of the bound ``resolution`` takes as an evaluation's resolution
FEW = "too few seeds"
VERDICTS = ("reproduced", "contradicted", "not separated", FEW)
RULE = (f"a comparison X > Y is *reproduced* where the {LEVEL:.0%} bootstrap interval of P(X > Y) lies above 0.5 "
        f"and the one-sided Mann–Whitney permutation p (X above Y, ties half) is below {ALPHA}, *contradicted* "
        f"where the interval lies below 0.5 and the p of Y above X is below {ALPHA}, *not separated* otherwise; "
        f"a cell with fewer than {MIN_SEEDS} seeds shows no interval (—) and gives no verdict ({FEW}); "
        f"two seeds tie where their success differs by less than the evaluation's resolution, "
        f"1 − {1 - RESOLUTION_LEVEL:.2f}^(1/N) for N evaluation episodes (about 3/N: the one-sided "
        f"{RESOLUTION_LEVEL:.0%} bound on a rate none of N episodes reached; 0.023 at 128 episodes, 0.089 at 32)")


def resolution(episodes) -> float:
    """The smallest difference in success an evaluation of ``episodes`` episodes resolves:
    1 − 0.05^(1/N), the one-sided 95% Clopper–Pearson upper bound on the success rate of a seed none
    of whose N evaluation episodes succeeded (about 3/N, the rule of three). 0 (exact ties only)
    where N is unknown (None or 0)."""
    if not episodes:
        return 0.0
    return float(1 - (1 - RESOLUTION_LEVEL) ** (1 / int(episodes)))


def tie_of(*episodes) -> float:
    """The tie width of a comparison between cells evaluated on these episode counts: the coarsest
    cell's ``resolution`` (the largest)."""
    return max((resolution(n) for n in episodes), default=0.0)


def _score(a, b, tie: float = 0.0):
    """1 where a > b, 0.5 where they tie (equal, or |a − b| < ``tie``), 0 where a < b, elementwise."""
    d = a - b
    same = (d == 0) | (np.abs(d) < tie)
    return np.where(same, 0.5, (d > 0).astype(float))


def _rows(x) -> np.ndarray:
    x = np.asarray(x, float)
    return x[None] if x.ndim == 1 else x


def iqm(x) -> np.ndarray | float:
    """Interquartile mean over the last axis (a float for one sample): ``floor(n / 4)`` values cut
    from each end, as ``scipy.stats.trim_mean(x, 0.25)``."""
    a = np.sort(_rows(x), axis=-1)
    n = a.shape[-1]
    cut = n // 4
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


def prob_improvement(x, y, tie: float = 0.0) -> float:
    """P(X > Y) + P(X = Y) / 2 over every pair of a seed of ``x`` and one of ``y``; a pair whose
    values differ by less than ``tie`` (an evaluation's ``resolution``) counts as equal."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    return float(_score(x[:, None], y[None, :], tie).mean())


def poi_ci(x, y, reps: int = REPS, level: float = LEVEL, seed: int = SEED, tie: float = 0.0) -> tuple:
    """(low, high): the bootstrap interval of ``prob_improvement(x, y, tie)``, each method's seeds
    resampled on their own."""
    rng = np.random.default_rng(seed)
    xs, ys = _resample(x, rng, reps), _resample(y, rng, reps)
    vals = _score(xs[:, :, None], ys[:, None, :], tie).mean(axis=(1, 2))
    a = 100 * (1 - level) / 2
    return float(np.percentile(vals, a)), float(np.percentile(vals, 100 - a))


def permutation_method(n: int, m: int, exact_max: int = EXACT_MAX, reps: int = PERMUTATIONS) -> str:
    """How ``permutation_p`` tests n seeds against m: "exact" (every split) or "Monte Carlo, R permutations"."""
    return "exact" if comb(n + m, n) <= exact_max else f"Monte Carlo, {reps:,} permutations"


def _null_u(x, y, exact_max: int, reps: int, seed: int, tie: float = 0.0):
    """(2U observed, 2U over the permutations, exact?): U = #(x > y) + #(x = y) / 2 of ``x``'s seeds
    against ``y``'s (a pair within ``tie`` equal), doubled to stay an integer, for the observed split
    and each permuted one. Each pooled value's doubled score against all the pooled values (itself
    a tie) is 2·#below + #tied, its doubled mid-rank less one where ``tie`` is 0; since a pair scores
    1 both ways round, the scores within one side sum to n²/2, so 2U of a side is its values' sum
    less n²."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    n, pooled = len(x), np.concatenate([x, y])
    rank2 = np.rint(2 * _score(pooled[:, None], pooled[None, :], tie).sum(1)).astype(np.int64)
    offset = n * n
    observed = int(rank2[:n].sum()) - offset
    exact = comb(len(pooled), n) <= exact_max
    if exact:
        picks = np.array(list(combinations(range(len(pooled)), n)), np.int64).reshape(-1, n)
    else:
        rng = np.random.default_rng(seed)
        picks = rng.permuted(np.tile(np.arange(len(pooled)), (reps, 1)), axis=1)[:, :n]
    return observed, rank2[picks].sum(1) - offset, exact


def permutation_p(x, y, alternative: str = "greater", exact_max: int = EXACT_MAX, reps: int = PERMUTATIONS,
                  seed: int = SEED, tie: float = 0.0) -> float:
    """The one-sided Mann-Whitney permutation p-value that a seed of ``x`` ends above one of ``y``
    (``alternative="greater"``; "less": below), ties counted half as in ``prob_improvement``: the
    share of the splits of the pooled seeds into len(x) and len(y) whose U is at least (at most) the
    observed one. Exact over every split up to ``exact_max`` of them; else ``reps`` seeded random
    splits, p = (1 + hits) / (1 + reps). NaN where a side is empty. Values within ``tie`` of each
    other tie, in the observed U and in every permuted one."""
    if alternative not in ("greater", "less"):
        raise ValueError(f"alternative must be 'greater' or 'less'; got {alternative!r}")
    return _p_values(x, y, exact_max, reps, seed, tie)[alternative]


def _p_values(x, y, exact_max: int = EXACT_MAX, reps: int = PERMUTATIONS, seed: int = SEED,
              tie: float = 0.0) -> dict:
    """{"greater": p, "less": p} from one enumeration (or one set of random splits)."""
    if len(x) == 0 or len(y) == 0:
        return {"greater": float("nan"), "less": float("nan")}
    observed, null, exact = _null_u(x, y, exact_max, reps, seed, tie)
    hits = {"greater": int((null >= observed).sum()), "less": int((null <= observed).sum())}
    return {k: h / len(null) if exact else (1 + h) / (1 + len(null)) for k, h in hits.items()}


def verdict(low: float, high: float, p_greater: float, p_less: float, enough: bool = True) -> str:
    """A claim "X beats Y" from the interval (low, high) of P(X > Y) and the one-sided permutation
    p-values of X above Y (``p_greater``) and of Y above X (``p_less``). The label rule:

    - fewer than ``MIN_SEEDS`` seeds in either cell (``enough`` false): "too few seeds", no label;
    - "reproduced" where low > 0.5 and p_greater < ``ALPHA``;
    - "contradicted" where high < 0.5 and p_less < ``ALPHA``;
    - "not separated" otherwise.

    The interval alone is not enough: against a cell of equal seeds it is the other cell's spread."""
    if not enough:
        return FEW
    if low > 0.5 and p_greater < ALPHA:
        return "reproduced"
    if high < 0.5 and p_less < ALPHA:
        return "contradicted"
    return "not separated"


def enough_seeds(*cells) -> bool:
    """Whether every cell has at least ``MIN_SEEDS`` seeds (enough to print an interval and judge)."""
    return all(len(c) >= MIN_SEEDS for c in cells)


def interval(lo: float, hi: float, *seeds: int) -> str:
    """``[lo, hi]`` as a table prints it; "—" where a cell it is drawn from (``seeds``: each cell's
    count) has fewer than ``MIN_SEEDS`` seeds."""
    return f"[{lo:.2f}, {hi:.2f}]" if min(seeds) >= MIN_SEEDS else "—"


def summary(x) -> dict:
    """One cell's final values over seeds: n, IQM and mean, each with its interval."""
    x = np.asarray(x, float)
    out = {"n": len(x)}
    for name, est in ESTIMATORS.items():
        lo, hi = bootstrap_ci(x, est)
        out.update({name: est(x), f"{name}_lo": lo, f"{name}_hi": hi})
    return out


def comparison(x, y, tie: float = 0.0) -> dict:
    """P(X > Y) with its interval, both one-sided permutation p-values (``p``: X above Y, ``p_less``:
    Y above X; ``test``: how they were computed), each cell's seeds (``n``) and the verdict they give
    (``few``: a cell below ``MIN_SEEDS``); values within ``tie`` (``tie_of`` the cells' evaluation
    episodes) count as ties throughout."""
    lo, hi = poi_ci(x, y, tie=tie)
    ok = enough_seeds(x, y)
    ps = _p_values(x, y, tie=tie)
    p, q = ps["greater"], ps["less"]
    return {"poi": prob_improvement(x, y, tie), "poi_lo": lo, "poi_hi": hi, "p": p, "p_less": q,
            "n": (len(x), len(y)), "tie": tie, "test": permutation_method(len(x), len(y)), "few": not ok,
            "verdict": verdict(lo, hi, p, q, ok)}


def p_text(c: dict) -> str:
    """A comparison's one-sided p-values as a table prints them, X above Y / Y above X, with how
    they were computed (exact or MC)."""
    def fmt(p):
        return "<0.001" if p < 0.001 else f"{p:.3f}"

    return f"{fmt(c['p'])} / {fmt(c['p_less'])} ({'exact' if c['test'] == 'exact' else 'MC'})"

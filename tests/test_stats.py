"""The verdicts' statistics (ucgr.report.stats) against scipy and brute force, and the label rule as
the tables print it (ucgr.report.verdicts, ucgr.report.cells)."""

import inspect
from itertools import combinations
from math import comb

import numpy as np
import pytest
from scipy import stats as sps

from ucgr.report import cells, stats, verdicts


def _brute_p(x, y, alternative="greater", tie=0.0):
    """Every split of the pooled seeds into len(x) and len(y), U = #(x > y) + #(x = y) / 2 (a pair
    within ``tie`` equal)."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    pooled, n = np.concatenate([x, y]), len(x)
    u = stats.prob_improvement(x, y, tie) * len(x) * len(y)
    null = []
    for pick in combinations(range(len(pooled)), n):
        mask = np.zeros(len(pooled), bool)
        mask[list(pick)] = True
        null.append(stats.prob_improvement(pooled[mask], pooled[~mask], tie) * len(x) * len(y))
    null = np.array(null)
    return float(np.mean(null >= u - 1e-9) if alternative == "greater" else np.mean(null <= u + 1e-9))


@pytest.mark.parametrize("n", list(range(1, 22)))
def test_iqm_is_scipys_trim_mean_of_a_quarter(n):
    """floor(n / 4) cut from each end (sizes not divisible by 4 included), as scipy's trim_mean."""
    rng = np.random.default_rng(n)
    for _ in range(5):
        x = rng.normal(size=n) ** 3
        assert stats.iqm(x) == pytest.approx(sps.trim_mean(x, 0.25), rel=1e-12, abs=1e-12)
    rows = rng.uniform(size=(7, n))   # over the last axis, a row at a time
    np.testing.assert_allclose(stats.iqm(rows), sps.trim_mean(rows, 0.25, axis=1), rtol=1e-12)


def test_iqm_convention_on_sizes_not_divisible_by_four():
    assert stats.iqm([0, 1, 2, 100, 7, 3]) == pytest.approx(np.mean([1, 2, 3, 7]))   # 6: one cut each end
    assert stats.iqm([5.0, 1.0, 9.0]) == pytest.approx(5.0)                             # 3: none cut, the mean
    assert stats.iqm(list(range(9))) == pytest.approx(np.mean(range(2, 7)))             # 9: two cut each end


def test_every_interval_takes_at_least_ten_thousand_resamples():
    assert stats.REPS >= 10_000 and stats.PERMUTATIONS >= 10_000
    for f in (stats.bootstrap_ci, stats.poi_ci):
        assert inspect.signature(f).parameters["reps"].default == stats.REPS


@pytest.mark.parametrize("n,m", [(8, 8), (3, 5), (6, 4), (9, 8), (1, 7)])
def test_permutation_p_is_scipys_exact_mann_whitney_without_ties(n, m):
    rng = np.random.default_rng(10 * n + m)
    for shift in (-0.8, 0.0, 0.5, 1.5):
        x, y = rng.normal(shift, 1, n), rng.normal(0, 1, m)
        for alt in ("greater", "less"):
            want = sps.mannwhitneyu(x, y, alternative=alt, method="exact").pvalue
            assert stats.permutation_p(x, y, alt) == pytest.approx(want, rel=1e-9, abs=1e-12)
    assert stats.permutation_method(n, m) == "exact"


@pytest.mark.parametrize("n,m", [(8, 8), (5, 4), (7, 8)])
def test_permutation_p_counts_ties_half_as_a_brute_force_enumeration(n, m):
    rng = np.random.default_rng(n + m)
    for _ in range(3):
        # bimodal seeds on a coarse grid: many ties within and across the two cells
        x = np.where(rng.uniform(size=n) < 0.5, 0.0, rng.integers(1, 4, n) / 4)
        y = np.where(rng.uniform(size=m) < 0.7, 0.0, rng.integers(1, 4, m) / 4)
        for alt in ("greater", "less"):
            assert stats.permutation_p(x, y, alt) == pytest.approx(_brute_p(x, y, alt), abs=1e-12)


def test_permutation_p_goes_monte_carlo_past_the_exact_limit_seeded():
    rng = np.random.default_rng(3)
    x, y = rng.normal(0.4, 1, 12), rng.normal(0, 1, 12)     # C(24, 12) = 2,704,156 splits
    assert comb(24, 12) > stats.EXACT_MAX
    assert stats.permutation_method(12, 12) == f"Monte Carlo, {stats.PERMUTATIONS:,} permutations"
    p = stats.permutation_p(x, y)
    assert p == stats.permutation_p(x, y)                    # the same random splits each time
    want = sps.mannwhitneyu(x, y, alternative="greater", method="exact").pvalue
    assert abs(p - want) < 4 * np.sqrt(want * (1 - want) / stats.PERMUTATIONS) + 1e-4
    assert stats.comparison(x, y)["test"].startswith("Monte Carlo")
    # below the limit the same samples are enumerated: the exact value
    assert stats.permutation_p(x[:8], y[:8]) == pytest.approx(
        sps.mannwhitneyu(x[:8], y[:8], alternative="greater", method="exact").pvalue)


def _nonzero_of(k, n):
    return np.r_[np.linspace(0.2, 0.9, k), np.zeros(n - k)]


def test_a_cell_of_equal_seeds_is_judged_at_the_stated_level():
    """Against eight zeros the bootstrap interval of P(X > Y) is the other cell's spread alone; the
    permutation test decides. 4 non-zero of 8: p = C(12, 4) / C(16, 8) = 0.038 (below 0.05:
    reproduced); 3 of 8: p = 0.10; 4 of 10: the interval lies above 0.5, yet p = 0.069: not
    separated, and not contradicted the other way round."""
    zeros = np.zeros(8)
    four = stats.comparison(_nonzero_of(4, 8), zeros)
    assert four["p"] == pytest.approx(comb(12, 4) / comb(16, 8)) and four["p"] < 0.05
    assert four["poi"] == 0.75 and four["poi_lo"] > 0.5 and four["verdict"] == "reproduced"
    three = stats.comparison(_nonzero_of(3, 8), zeros)
    assert three["p"] == pytest.approx(comb(13, 5) / comb(16, 8)) == pytest.approx(0.1)
    assert three["verdict"] == "not separated"
    ten = stats.comparison(_nonzero_of(4, 10), zeros)
    assert ten["poi_lo"] > 0.5                               # the interval alone would say reproduced
    assert ten["p"] == pytest.approx(comb(14, 6) / comb(18, 10)) == pytest.approx(0.0686, abs=1e-4)
    assert ten["verdict"] == "not separated"
    back = stats.comparison(zeros, _nonzero_of(4, 10))
    assert back["poi_hi"] < 0.5 and back["p_less"] == pytest.approx(ten["p"])
    assert back["verdict"] == "not separated"
    assert stats.comparison(zeros, _nonzero_of(4, 8))["verdict"] == "contradicted"
    tied = stats.comparison(zeros, zeros)                    # all ties: P = 0.5, p = 1 both ways
    assert (tied["poi"], tied["p"], tied["p_less"], tied["verdict"]) == (0.5, 1.0, 1.0, "not separated")


def test_the_label_rule():
    assert stats.verdict(0.55, 0.9, 0.04, 0.99) == "reproduced"
    assert stats.verdict(0.55, 0.9, 0.05, 0.99) == "not separated"   # the interval alone is not enough
    assert stats.verdict(0.45, 0.9, 0.001, 0.99) == "not separated"  # nor the test alone
    assert stats.verdict(0.1, 0.45, 0.99, 0.04) == "contradicted"
    assert stats.verdict(0.1, 0.45, 0.99, 0.06) == "not separated"
    assert stats.verdict(0.6, 0.9, 0.001, 0.99, enough=False) == stats.FEW
    for word in ("above 0.5", "below 0.5", str(stats.ALPHA), f"fewer than {stats.MIN_SEEDS} seeds", "—"):
        assert word in stats.RULE


def test_a_verdict_needs_eight_seeds_a_side():
    rng = np.random.default_rng(0)
    c = stats.comparison(rng.uniform(0.8, 1, 3), rng.uniform(0, 0.2, 8))
    assert c["few"] and c["verdict"] == stats.FEW and c["n"] == (3, 8)
    assert stats.comparison(rng.uniform(0.8, 1, 8), rng.uniform(0, 0.2, 8))["verdict"] == "reproduced"
    assert stats.interval(0.1, 0.2, 3) == "—" and stats.interval(0.1, 0.2, 8, 3) == "—"
    assert stats.interval(0.1, 0.2, 8) == "[0.10, 0.20]" and stats.interval(0.1, 0.2, 8, 10) == "[0.10, 0.20]"
    assert stats.p_text({"p": 1 / comb(16, 8), "p_less": 0.0386, "test": "exact"}) == "<0.001 / 0.039 (exact)"


def test_a_claim_whose_comparisons_disagree_is_mixed():
    assert verdicts.combine(["reproduced", "contradicted"]) == "mixed"
    assert verdicts.combine(["contradicted", "not separated", "reproduced"]) == "mixed"
    assert verdicts.combine(["reproduced", "reproduced"]) == "reproduced"
    assert verdicts.combine(["contradicted", "not separated"]) == "contradicted"
    assert verdicts.combine(["reproduced", "not separated"]) == "not separated"
    assert verdicts.combine(["reproduced", stats.FEW]) == stats.FEW
    assert verdicts.combine(["contradicted", stats.FEW]) == "contradicted"
    assert verdicts.combine(["reproduced", None]) is None


def _cell(values, steps=1000, episodes=None):
    return {"values": np.asarray(values, float), "steps": steps, "seeds": len(values), "run": "r",
            "episodes": episodes}


def test_the_resolution_of_an_evaluation_is_the_bound_on_a_rate_none_of_its_episodes_reached():
    """1 − 0.05^(1/N): the one-sided 95% Clopper–Pearson upper bound for 0 successes of N (scipy's
    beta quantile), about 3/N; the coarser of two cells sets a comparison's tie."""
    for n in (8, 32, 128, 1000):
        assert stats.resolution(n) == pytest.approx(sps.beta.ppf(0.95, 1, n), rel=1e-9)
        assert 2 / n < stats.resolution(n) < 3 / n
    assert stats.resolution(128) == pytest.approx(0.0231, abs=1e-4)
    assert stats.resolution(32) == pytest.approx(0.0894, abs=1e-4)
    assert stats.resolution(None) == stats.resolution(0) == 0.0
    assert stats.tie_of(128, 32) == stats.resolution(32) and stats.tie_of(None, None) == 0.0
    assert "resolution" in stats.RULE and "3/N" in stats.RULE


def test_a_difference_below_the_resolution_is_a_tie_in_every_statistic():
    tie = stats.resolution(128)
    assert stats.prob_improvement([2 / 128], [0.0], tie) == 0.5          # 2 of 128 against 0: a tie
    assert stats.prob_improvement([3 / 128], [0.0], tie) == 1.0          # 3 of 128: above the resolution
    assert stats.prob_improvement([2 / 128], [0.0]) == 1.0               # without a tie width: exact ties only
    assert stats.poi_ci([2 / 128] * 8, [0.0] * 8, tie=tie) == (0.5, 0.5)
    rng = np.random.default_rng(7)
    for _ in range(3):   # the permutation test as a brute-force enumeration of U with that tie width
        x = np.where(rng.uniform(size=6) < 0.5, 0.0, rng.integers(1, 6, 6) / 128)
        y = np.where(rng.uniform(size=5) < 0.7, 0.0, rng.integers(1, 6, 5) / 128)
        for alt in ("greater", "less"):
            assert stats.permutation_p(x, y, alt, tie=tie) == pytest.approx(_brute_p(x, y, alt, tie), abs=1e-12)


def test_eight_zeros_against_one_seed_at_two_of_128_episodes_is_not_reproduced(monkeypatch):
    """FourRooms' fixed draw, the cells the old rule called reproduced (p 0.038, the floor for four
    non-zero seeds of 8): one of ucgr's four is 2 of 128 episodes, below the evaluation's resolution,
    so it ties with the zeros: three non-zero seeds, p 0.10, not separated."""
    ucgr = np.array([80, 124, 8, 0, 0, 2, 0, 0]) / 128
    zeros = np.zeros(8)
    old = stats.comparison(ucgr, zeros)                                  # exact ties only: the old rule
    assert old["p"] == pytest.approx(comb(12, 4) / comb(16, 8)) and old["verdict"] == "reproduced"
    new = stats.comparison(ucgr, zeros, tie=stats.tie_of(128, 128))
    assert new["poi"] == pytest.approx(0.5 + 3 / 16)
    assert new["p"] == pytest.approx(comb(13, 5) / comb(16, 8)) and new["verdict"] == "not separated"
    three = np.array([80, 124, 8, 0, 0, 3, 0, 0]) / 128                # 3 of 128 is resolved: still reproduced
    assert stats.comparison(three, zeros, tie=stats.tie_of(128, 128))["verdict"] == "reproduced"
    # as the tables judge run folders: each cell's evaluation episodes set the tie
    data = {("t", "substate", "easy", "ucgr"): _cell(ucgr, episodes=128),
            ("t", "substate", "easy", "achieved"): _cell(zeros, episodes=128)}
    monkeypatch.setattr(verdicts, "finals", lambda folders, by=None: data)
    md = verdicts.claims_table([], [("c", "ucgr ahead", [("t", "substate", "easy", "ucgr", "achieved")])])
    row = md.splitlines()[2].split("|")
    assert "(not separated)" in row[6] and row[-2].strip() == "**not separated**"
    assert "**" not in verdicts.summary_table([]).splitlines()[2]       # no bold cell either


def test_a_cell_not_run_says_so_and_a_dash_is_only_a_missing_interval(monkeypatch):
    rng = np.random.default_rng(4)
    data = {("t", "substate", "easy", "ucgr"): _cell(rng.uniform(0.8, 1, 8)),
            ("t", "substate", "easy", "crl"): _cell(rng.uniform(0, 0.2, 3))}
    monkeypatch.setattr(verdicts, "finals", lambda folders, by=None: data)
    row = [c.strip() for c in verdicts.summary_table([]).splitlines()[2].split("|")]
    assert row[3] == row[4] == "not run" and row[5].endswith("— (3)")   # mega, achieved not run; crl: no interval
    md = verdicts.claims_table([], [("c", "ucgr ahead of mega", [("t", "substate", "easy", "ucgr", "mega")])])
    cols = [c.strip() for c in md.splitlines()[2].split("|")]
    assert "—" not in md.splitlines()[2] and cols[6] == "not run" and cols[-2] == "**not run**"


def test_the_claims_table_prints_the_rule_no_interval_for_three_seeds_and_mixed(monkeypatch):
    rng = np.random.default_rng(1)
    hi, lo = rng.uniform(0.8, 1, 8), rng.uniform(0, 0.2, 8)
    data = {("t", "substate", "easy", "a"): _cell(hi), ("t", "substate", "easy", "b"): _cell(lo),
            ("t", "substate", "easy", "c"): _cell(rng.uniform(0.8, 1, 3)),
            ("u", "substate", "easy", "a"): _cell(lo), ("u", "substate", "easy", "b"): _cell(hi)}
    monkeypatch.setattr(verdicts, "finals", lambda folders: data)
    claims = [("one", "a ahead of b on t and u", [("t", "substate", "easy", "a", "b"),
                                                   ("u", "substate", "easy", "a", "b")]),
              ("two", "c ahead of b", [("t", "substate", "easy", "c", "b")])]
    md = verdicts.claims_table([], claims).splitlines()
    first, second, third = (ln.split("|") for ln in md[2:5])
    assert first[-2].strip() == "**mixed**" and "(reproduced)" in first[6] and "(contradicted)" in second[6]
    assert "[" in first[6] and "(exact)" in first[7]
    assert third[5].strip() == "3, 8" and third[6].strip() == "1.00 — (too few seeds)"
    assert third[-2].strip() == f"**{stats.FEW}**"
    legend = md[-1]
    assert stats.RULE in legend and verdicts.CLAIM_RULE in legend


def test_the_summary_table_prints_no_interval_under_eight_seeds(monkeypatch):
    rng = np.random.default_rng(2)
    data = {("t", "substate", "easy", "ucgr"): _cell(rng.uniform(0.8, 1, 8)),
            ("t", "substate", "easy", "crl"): _cell(rng.uniform(0, 0.2, 3))}
    monkeypatch.setattr(verdicts, "finals", lambda folders: data)
    row = verdicts.summary_table([]).splitlines()[2].split("|")
    assert "[" in row[2] and "(8)" in row[2] and "**" not in row[2]   # no verdict against a 3-seed cell
    assert row[5].strip().endswith("— (3)")


def test_the_final_table_prints_no_interval_under_eight_seeds(tmp_path):
    rng = np.random.default_rng(3)

    def row(method, values):
        st = stats.summary(values)
        r = {"task": "t", "goal": "substate", "eval_set": "easy", "method": method, "settings": "",
             "seeds": len(values), "env_steps": 1000, "run": method, "pooled": ""}
        for m in cells.METRICS:
            r[f"{m}_mean"], r[f"{m}_std"] = float(np.mean(values)), float(np.std(values))
        r.update({f"success_{k}": st[k] for k in ("iqm", "iqm_lo", "iqm_hi", "mean_lo", "mean_hi")})
        r["success_values"] = " ".join(f"{v:.6g}" for v in values)
        return r

    rows = [row("ucgr", rng.uniform(0.8, 1, 8)), row("mega", rng.uniform(0, 0.2, 8)), row("crl", rng.uniform(0, 1, 3))]
    md, _ = cells.write_final_table(rows, tmp_path / "final")
    lines = md.read_text().splitlines()
    table = [ln.split("|") for ln in lines if ln.startswith("| t |")]
    ucgr, mega, crl = table[:3]
    assert "[" in ucgr[8] and "[" in mega[8] and "**" not in ucgr[8]    # not bold: crl has 3 seeds
    assert crl[8].strip().endswith(" —") and crl[9].strip().endswith(" —")
    pairs = {(c[4].strip(), c[5].strip()): c for c in table[3:]}
    assert pairs[("ucgr", "mega")][8].strip() == "reproduced" and "[" in pairs[("ucgr", "mega")][6]
    assert pairs[("ucgr", "crl")][8].strip() == stats.FEW and pairs[("ucgr", "crl")][6].strip().endswith(" —")
    assert stats.RULE in md.read_text()


def _exact_bootstrap(x, estimator):
    """The bootstrap distribution of ``estimator`` over ``x``, exact: every multiset of len(x) draws
    with its multinomial probability. Returns (values, probabilities), sorted by value."""
    from itertools import combinations_with_replacement
    from math import factorial, prod

    x = np.asarray(x, float)
    n, vals, probs = len(x), [], []
    for pick in combinations_with_replacement(range(n), n):
        counts = np.bincount(pick, minlength=n)
        vals.append(estimator(np.repeat(x, counts)))
        probs.append(factorial(n) / prod(factorial(int(c)) for c in counts) / n ** n)
    order = np.argsort(vals, kind="stable")
    return np.asarray(vals)[order], np.asarray(probs)[order]


def _quantile(vals, probs, q):
    return float(vals[np.searchsorted(np.cumsum(probs), q - 1e-12)])


SAMPLES = {"bimodal with ties": [0, 0, 0, 1, 1, 1, 1, 0.75], "continuous": [0.12, 0.55, 0.31, 0.9, 0.47, 0.05, 0.66, 0.8],
           "one outlier": [0.5, 0.52, 0.49, 0.51, 0.5, 0.48, 0.53, 0.0]}


@pytest.mark.parametrize("name", list(SAMPLES))
@pytest.mark.parametrize("estimator", ["iqm", "mean"])
def test_bootstrap_interval_against_the_exact_bootstrap_and_scipys_percentile_method(name, estimator):
    """8 seeds: the interval's ends lie where the exact bootstrap distribution (every resample,
    enumerated) puts its 2.5% and 97.5% quantiles, within the Monte-Carlo error of 10,000 resamples
    (a quantile level off by 0.6 points, 4 standard errors); so do scipy.stats.bootstrap's
    (percentile method), the independent reference."""
    x, est = SAMPLES[name], stats.ESTIMATORS[estimator]
    vals, probs = _exact_bootstrap(x, est)
    ref = sps.bootstrap((np.asarray(x, float),), lambda a, axis=-1: np.apply_along_axis(est, axis, a)
                        if estimator == "iqm" else np.mean(a, axis=axis), method="percentile", n_resamples=10_000,
                        confidence_level=0.95, random_state=np.random.default_rng(1)).confidence_interval
    for lo, hi in (stats.bootstrap_ci(x, est), (ref.low, ref.high)):
        assert _quantile(vals, probs, 0.019) <= lo <= _quantile(vals, probs, 0.031), (lo, name)
        assert _quantile(vals, probs, 0.969) <= hi <= _quantile(vals, probs, 0.981), (hi, name)


@pytest.mark.parametrize("x,y", [([1, 1, 0.5, 0, 0, 1], [0, 0, 0.5, 1, 0, 0]),
                                 ([0, 0, 0, 0, 1, 1, 1, 1], [0, 0, 0, 0, 0, 0, 0, 0]),
                                 ([0.5, 0.5, 0.25, 1], [0.5, 0.25, 0.25, 0, 0.5])])
def test_permutation_p_with_ties_is_scipys_exact_permutation_test(x, y):
    """Ties counted half (U = #(x > y) + #(x = y) / 2), both tails, against
    scipy.stats.permutation_test of that statistic over every split (independent samples)."""
    u = lambda a, b, axis=-1: ((a[..., :, None] > b[..., None, :]).sum((-2, -1))   # noqa: E731
                               + 0.5 * (a[..., :, None] == b[..., None, :]).sum((-2, -1)))
    for alt in ("greater", "less"):
        ref = sps.permutation_test((np.asarray(x, float), np.asarray(y, float)), u, permutation_type="independent",
                                   alternative=alt, n_resamples=np.inf, vectorized=True)
        assert stats.permutation_method(len(x), len(y)) == "exact"
        assert stats.permutation_p(x, y, alt) == pytest.approx(ref.pvalue, abs=1e-12), alt

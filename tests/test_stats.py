"""Pairwise tests of the compare table: normality check, then paired t or Wilcoxon."""

import math
from itertools import product

import numpy as np
import pytest
from scipy import stats as sps

from testbed.stats import _wilcoxon_z, paired_test, stars


def test_stars_thresholds():
    assert [stars(p) for p in (0.2, 0.05, 0.049, 0.009, 0.0009, None)] == ["N.S.", "N.S.", "*", "**", "***", "-"]


def test_normal_differences_use_paired_t_with_df():
    rng = np.random.default_rng(1)
    a = rng.normal(90, 3, 20)
    b = a - rng.normal(5, 1, 20)
    t = paired_test("mloii", "boir", "accuracy", a, b)
    assert t.test == "paired-t" and t.df == 19
    ref = sps.ttest_rel(a, b)
    assert math.isclose(t.statistic, ref.statistic) and math.isclose(t.p, ref.pvalue)
    assert t.stars == "***" and t.statistic_text().startswith("t(19) = ")


def test_skewed_differences_use_wilcoxon_z():
    a = np.array([1.0] * 15 + [30.0, 40.0, 55.0, 70.0, 90.0])
    b = np.zeros(20)
    t = paired_test("a", "b", "log_loss", a, b)
    assert t.normality_p < 0.05 and t.test == "wilcoxon" and t.df is None
    # Z from the normal approximation agrees with the two-sided p-value scipy reports.
    assert math.isclose(t.p, 2 * sps.norm.sf(abs(t.statistic)), rel_tol=1e-6)
    assert t.statistic > 0 and t.stars == "***"


def test_identical_values_are_not_significant():
    a = np.full(20, 50.0)
    t = paired_test("a", "b", "accuracy", a, a.copy())
    assert t.stars == "N.S." and t.statistic is None


def test_p_values_near_a_threshold_keep_a_fourth_digit():
    from testbed.stats import PairedTest

    def text(p):
        return PairedTest("a", "b", "accuracy", 0.5, "paired-t", 1.0, 19, p, stars(p)).p_text()

    assert text(0.0103) == "p = .0103 *" and text(0.0098) == "p = .0098 **"
    # cut, not rounded: the figure never reaches the threshold its stars say it is under
    assert text(0.04996) == "p = .0499 *" and text(0.00999) == "p = .0099 **" and text(0.05004) == "p = .0500 N.S."
    assert text(0.010089) == "p = .0101 *"
    # within a rounding error below a threshold: still under it
    assert text(0.04999999999) == "p = .0499 *" and text(0.00999999999) == "p = .0099 **"
    assert text(np.float64(0.0499)) == "p = .0499 *"  # a numpy float as well
    assert text(0.2345) == "p = .234 N.S." and text(0.0004) == "p < .001 ***"


def test_the_same_non_zero_difference_in_every_trial_is_significant():
    """A constant is not normal, and it is the clearest difference there is: Wilcoxon, not p = 1."""
    x = np.linspace(80, 90, 20)
    t = paired_test("a", "b", "accuracy", x + 10, x)
    assert t.test == "wilcoxon" and t.normality_p is None and t.statistic > 0 and t.stars == "***"
    assert paired_test("a", "b", "accuracy", x, x + 10).statistic < 0


def test_differences_equal_but_for_rounding_tie():
    """100 - 100 * 2/3 and 100 * 2/3 - 100 * 1/3 are the same difference: ranked as a tie, the
    test is the one for four equal differences."""
    third, two_thirds = 100 * 1 / 3, 100 * 2 / 3
    assert 100 - two_thirds != two_thirds - third
    rounded = paired_test("a", "b", "accuracy", [100.0, two_thirds] * 2, [two_thirds, third] * 2)
    exact = paired_test("a", "b", "accuracy", [100 - two_thirds] * 4, [0.0] * 4)
    assert rounded == exact and rounded.test == "wilcoxon" and rounded.normality_p is None


def test_too_few_trials_get_no_test_and_nan_is_refused():
    t = paired_test("a", "b", "accuracy", np.array([1.0, 2.0]), np.array([0.0, 0.5]))
    assert t.test == "none" and t.p is None and t.stars == "-" and t.p_text() == "-"
    with pytest.raises(ValueError, match="must be finite"):
        paired_test("a", "b", "accuracy", np.array([1.0, np.nan, 2.0]), np.zeros(3))


def test_few_differences_get_the_exact_wilcoxon_p():
    """Five trials, all better by the same amount: of the 32 sign patterns two are as extreme,
    p = .0625. The normal approximation says .025 and a star."""
    x = np.linspace(80, 90, 5)
    t = paired_test("a", "b", "accuracy", x + 10, x)
    assert t.test == "wilcoxon" and t.p == 0.0625 and t.stars == "N.S."
    assert t.statistic == pytest.approx(7.5 / math.sqrt(11.25))  # Z is still the approximation's


@pytest.mark.parametrize("diff", [
    [3.0, -1.0, 4.0, 1.5, 5.0, 9.0, 2.6, -5.3, 5.8],  # no ties: scipy's exact test
    [2.0, 2.0, -1.0, 3.0, 3.0, 3.0, 7.0, -0.5],  # ties: every sign pattern, counted here
])
def test_exact_wilcoxon_p_counts_every_sign_pattern(diff):
    d = np.array(diff)
    _, p = _wilcoxon_z(d)
    ranks = sps.rankdata(np.abs(d))
    observed = abs(ranks[d > 0].sum() - ranks.sum() / 2)
    patterns = [abs(ranks[np.array(s, bool)].sum() - ranks.sum() / 2) for s in product([0, 1], repeat=d.size)]
    assert p == pytest.approx(np.mean([w >= observed - 1e-9 for w in patterns]))
    if len(set(np.abs(d))) == d.size:
        assert p == pytest.approx(sps.wilcoxon(d, method="exact").pvalue)


def test_ten_differences_keep_the_normal_approximation():
    d = np.array([3.0, -1.0, 4.0, 1.5, 5.0, 9.0, 2.6, -5.3, 5.8, 9.7])
    z, p = _wilcoxon_z(d)
    assert p == pytest.approx(2 * sps.norm.sf(abs(z)))


def test_a_paired_t_test_carries_the_mean_difference_its_t_interval_and_d_z():
    rng = np.random.default_rng(1)
    a = rng.normal(90, 3, 20)
    b = a - rng.normal(5, 1, 20)
    t = paired_test("a", "b", "accuracy", a, b)
    ci = sps.ttest_rel(a, b).confidence_interval(0.95)
    assert t.test == "paired-t" and t.difference == pytest.approx(np.mean(a - b))
    assert (t.ci_low, t.ci_high) == (pytest.approx(ci.low), pytest.approx(ci.high))
    assert t.effect_size == pytest.approx(np.mean(a - b) / np.std(a - b, ddof=1))


def _walsh_averages(d):
    d = np.asarray(d, dtype=float)
    return np.sort((np.add.outer(d, d) / 2)[np.triu_indices(d.size)])


@pytest.mark.parametrize("seed", range(40))
def test_hodges_lehmann_picks_the_walsh_averages_a_full_listing_gives(seed):
    """Bisection on the pair sums finds the same order statistics as sorting all n(n+1)/2
    Walsh averages, ties and rounded values included."""
    from testbed.stats import _signed_rank_cut, hodges_lehmann

    rng = np.random.default_rng(seed)
    n = int(rng.integers(3, 90))
    d = np.round(rng.standard_t(2, n) * rng.choice([1e-3, 1.0, 100.0]), int(rng.integers(0, 4)))
    w = _walsh_averages(d)
    m, cut = w.size, _signed_rank_cut(n)
    estimate, low, high = hodges_lehmann(d)
    close = dict(rel=1e-12, abs=1e-12)
    assert estimate == pytest.approx((w[(m + 1) // 2 - 1] + w[m // 2]) / 2, **close)
    if n < 6:
        assert cut == 0 and low is None and high is None
    else:
        assert (low, high) == (pytest.approx(w[cut - 1], **close), pytest.approx(w[m - cut], **close))


def test_the_signed_rank_cut_matches_the_published_critical_values():
    """Two-sided .05 critical values of the Wilcoxon signed-rank table (reject at W <= T): the
    interval's ends are the (T + 1)-th Walsh averages from either end."""
    from testbed.stats import _signed_rank_cut

    table = {6: 0, 7: 2, 8: 3, 9: 5, 10: 8, 11: 10, 12: 13, 13: 17, 14: 21, 15: 25, 20: 52, 25: 89, 30: 137,
             50: 434}
    assert {n: _signed_rank_cut(n) - 1 for n in table} == table
    assert [_signed_rank_cut(n) for n in (3, 4, 5)] == [0, 0, 0]


def test_the_approximate_cut_is_the_exact_one_or_a_rank_wider():
    """Where EXACT_CI_UPTO hands over: the plain normal approximation is 2 ranks wider at 400."""
    from testbed.stats import EXACT_CI_UPTO, _approximate_cut, _exact_cut

    ns = (6, 20, 120, 200, 400, 837, EXACT_CI_UPTO)
    gaps = {n: _exact_cut(n) - _approximate_cut(n) for n in ns}
    assert gaps == {**dict.fromkeys(ns, 0), 837: 1}
    assert _exact_cut(400) == 35567 and _exact_cut(EXACT_CI_UPTO) == 232347


def test_the_hodges_lehmann_interval_holds_the_shifts_the_wilcoxon_test_accepts():
    """Inverting scipy's exact signed-rank test: a shift inside the interval is not rejected at
    .05, one just outside it is."""
    d = np.array([3.1, -1.2, 4.4, 1.5, 5.9, 9.6, 2.7, -5.3, 5.8, 9.7, 0.35, 7.05, 2.2, -0.8])
    from testbed.stats import hodges_lehmann

    estimate, low, high = hodges_lehmann(d)

    def p(shift):
        return sps.wilcoxon(d - shift, method="exact").pvalue

    assert low < estimate < high
    assert p(low + 1e-9) >= 0.05 and p(high - 1e-9) >= 0.05 and p(estimate) >= 0.05
    assert p(low - 1e-6) < 0.05 and p(high + 1e-6) < 0.05


def test_a_wilcoxon_test_carries_the_hodges_lehmann_estimate_and_r():
    a = np.array([1.0] * 15 + [30.0, 40.0, 55.0, 70.0, 90.0])
    t = paired_test("a", "b", "log_loss", a, np.zeros(20))
    assert t.test == "wilcoxon" and t.difference == 1.0 and t.ci_low == 1.0
    assert t.ci_high == pytest.approx(_walsh_averages(a)[210 - 53])
    assert t.effect_size == pytest.approx(t.statistic / math.sqrt(20))
    nothing = paired_test("a", "b", "accuracy", np.full(20, 50.0), np.full(20, 50.0))
    assert (nothing.difference, nothing.ci_low, nothing.ci_high, nothing.effect_size) == (0.0, 0.0, 0.0, None)
    few = paired_test("a", "b", "accuracy", np.arange(5.0) + 10, np.arange(5.0))
    assert few.difference == 10.0 and few.ci_low is None and few.ci_high is None
    assert paired_test("a", "b", "accuracy", [1.0, 2.0], [0.0, 0.0]).difference is None

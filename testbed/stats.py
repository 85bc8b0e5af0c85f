"""Pairwise comparison of two estimators over the same trials, as in the MLOII paper's Table 1.

The paired differences a - b are checked for normality with Shapiro-Wilk; if normal (p >= .05)
a paired t-test is used (reported as t(df)), otherwise the Wilcoxon signed-rank test (reported
as Z, from the normal approximation, with ties corrected and zero differences dropped). Its
p-value is that approximation's, as SPSS and the paper's Table 1 give it, from EXACT_BELOW
non-zero differences on; below that it is exact (every sign pattern of the ranks, ties
included), since there the approximation can put a star on a p of .0625 (five differences, all
of one sign).
Differences that are all the same non-zero value skip the normality check (a constant is not
normally distributed) and go to the Wilcoxon test; differences that are all zero need no test
(p = 1). Fewer than 3 pairs get no test (stars "-").

Differences are rounded to TIE_DECIMALS decimals first, so that differences equal but for the
float rounding of the values they come from tie (and two that straddle a rounding boundary at
the tenth decimal still do not: that is the price of a simple rule).

Both statistics are signed as a - b: positive when a's values are higher. The paper's Table 1
gives every Z as -|Z| (as SPSS prints it) and t for the second method minus the first.
p-values are two-sided and not corrected for multiple comparisons (nor are the paper's).

Beyond the paper, each test carries the size of the difference a - b with a 95 % confidence
interval, as the test sees it: beside a paired t-test the mean difference, its t interval and
Cohen's d_z (mean over SD of the differences); beside a Wilcoxon test the Hodges-Lehmann
estimate (the median of the Walsh averages (d_i + d_j) / 2, i <= j) with its distribution-free
interval (the Walsh averages between the signed-rank test's critical values, from its exact
distribution without ties up to EXACT_CI_UPTO differences, from a corrected normal
approximation beyond; with ties the coverage is approximate) and r = Z / sqrt(n). With fewer than 6
differences no 95 % interval exists for the Wilcoxon case (its widest one covers 94 % at 5).
"""

from __future__ import annotations

import functools
import math
from dataclasses import asdict, dataclass
from decimal import ROUND_FLOOR, Decimal

import numpy as np
from scipy import stats

ALPHA_NORMAL = 0.05
FOUR_DIGITS = Decimal("0.0001")
# Paired differences are compared at this many decimals: closer ones tie, smaller ones are 0.
TIE_DECIMALS = 10
# Fewer non-zero differences than this get the Wilcoxon test's exact p-value (at most 2**9 sign
# patterns to count); from 5 to 8 the normal approximation can be under .05 where it is not.
EXACT_BELOW = 10
CONFIDENCE = 0.95
# Up to this many differences the Hodges-Lehmann interval uses the signed-rank statistic's exact
# distribution (about n**3 / 4 additions: 0.4 s at 1000, once per n), beyond it the normal
# approximation with the Cornish-Fisher term for the statistic's fourth cumulant. From 6 to 1000
# that gives the exact cut at all n but 64, 837 and 880, one rank wider there, and at 1500, 2000,
# 2500 and 3000 the exact one; the plain normal approximation is 1-3 ranks wider at n = 400-1000.
EXACT_CI_UPTO = 1000


@dataclass(frozen=True)
class PairedTest:
    """One pairwise test between estimators `a` and `b` on one metric."""

    a: str
    b: str
    metric: str
    normality_p: float | None
    test: str
    statistic: float | None
    df: int | None
    p: float | None
    stars: str
    n: int = 0  # the pairs (trials both estimators scored) behind the test
    difference: float | None = None  # a - b: the mean (paired-t) or Hodges-Lehmann (wilcoxon) estimate
    ci_low: float | None = None  # its 95 % confidence interval
    ci_high: float | None = None
    effect_size: float | None = None  # Cohen's d_z (paired-t) or r = Z / sqrt(n) (wilcoxon)

    def as_dict(self) -> dict:
        """The test's fields, as compare.json holds them."""
        return asdict(self)

    def statistic_text(self) -> str:
        """The statistic in the paper's form, to three decimals: t(19) = -13.830 or Z = -2.200."""
        if self.statistic is None:
            return "-"
        if self.test == "paired-t":
            return f"t({self.df}) = {self.statistic:.3f}"
        return f"Z = {self.statistic:.3f}"

    def p_text(self) -> str:
        """The p-value as the tables print it, with its stars: '-' without a test."""
        if self.p is None:
            return "-"
        if self.p < 0.001:
            return f"p < .001 {self.stars}"
        near = round(self.p, 3)
        if near not in (0.01, 0.05):
            return f"p = {self.p:.3f} {self.stars}".replace("0.", ".", 1)
        # Near a threshold four digits; below it they are cut (from the shortest decimal that
        # reads back as p, so .0499 stays .0499), never rounded up to it, so that the figure and
        # the stars agree: .0499 is *, .0500 is N.S., .0101 is *, .0099 is **.
        shown = round(self.p, 4) if self.p >= near else Decimal(repr(float(self.p))).quantize(FOUR_DIGITS, ROUND_FLOOR)
        return f"p = {shown:.4f} {self.stars}".replace("0.", ".", 1)


def stars(p: float | None) -> str:
    """Significance marks: N.S., * < .05, ** < .01, *** < .001; "-" when no test was made."""
    if p is None:
        return "-"
    if not math.isfinite(p) or p >= 0.05:
        return "N.S."
    if p < 0.001:
        return "***"
    if p < 0.01:
        return "**"
    return "*"


def paired_test(a: str, b: str, metric: str, values_a: np.ndarray, values_b: np.ndarray) -> PairedTest:
    """Compare paired per-trial values of two estimators (a minus b)."""
    x = np.asarray(values_a, dtype=float)
    y = np.asarray(values_b, dtype=float)
    if x.shape != y.shape:
        raise ValueError(f"paired values differ in length: {x.shape} vs {y.shape}")
    if not (np.isfinite(x).all() and np.isfinite(y).all()):
        raise ValueError("paired values must be finite (leave out the trials an estimator failed)")
    diff = x - y
    n = diff.size
    if n < 3:  # Shapiro-Wilk needs 3 values
        return PairedTest(a, b, metric, None, "none", None, None, None, stars(None), n)
    # Mathematically equal differences can differ in the last bit (100 - 100 * 2/3 is not
    # 100 * 2/3 - 100 * 1/3): rounded, they are equal, and a rounding error is no difference.
    snapped = np.round(diff, TIE_DECIMALS)
    if not snapped.any():
        return PairedTest(a, b, metric, None, "none", None, None, 1.0, stars(1.0), n, 0.0, 0.0, 0.0, None)
    # A constant is not normally distributed: its test is the Wilcoxon, without the check.
    constant = bool((snapped == snapped[0]).all())
    normality_p = None if constant else float(stats.shapiro(diff).pvalue)
    if normality_p is not None and normality_p >= ALPHA_NORMAL:
        result = stats.ttest_rel(x, y)
        mean, sd = float(diff.mean()), float(diff.std(ddof=1))
        half = float(stats.t.ppf((1 + CONFIDENCE) / 2, n - 1)) * sd / math.sqrt(n)
        return PairedTest(a, b, metric, normality_p, "paired-t", float(result.statistic), n - 1,
                          float(result.pvalue), stars(float(result.pvalue)), n,
                          mean, mean - half, mean + half, mean / sd if sd > 0 else None)
    z, p = _wilcoxon_z(snapped)
    estimate, low, high = hodges_lehmann(snapped)
    return PairedTest(a, b, metric, normality_p, "wilcoxon", z, None, p, stars(p), n,
                      estimate, low, high, z / math.sqrt(n))


def hodges_lehmann(diff: np.ndarray) -> tuple[float, float | None, float | None]:
    """The Hodges-Lehmann estimate of the differences' centre and its CONFIDENCE interval (None
    where fewer than 6 differences cannot reach 95 %): Walsh averages picked by rank."""
    d = np.sort(np.asarray(diff, dtype=float))
    n = d.size
    m = n * (n + 1) // 2
    estimate = (_walsh_average(d, (m + 1) // 2) + _walsh_average(d, m // 2 + 1)) / 2
    cut = _signed_rank_cut(n)
    if cut == 0:
        return estimate, None, None
    return estimate, _walsh_average(d, cut), _walsh_average(d, m + 1 - cut)


def _signed_rank_cut(n: int) -> int:
    """The rank k of the interval's ends: the smallest W+ a two-sided signed-rank test at level
    1 - CONFIDENCE accepts, i.e. one more than the largest w with P(W+ <= w) <= (1 - CONFIDENCE) / 2;
    0 when no w qualifies (n < 6)."""
    return _exact_cut(n) if n <= EXACT_CI_UPTO else _approximate_cut(n)


@functools.lru_cache(maxsize=None)
def _exact_cut(n: int) -> int:
    """`_signed_rank_cut` from W+'s exact distribution, kept up to its median (the cut is below it)."""
    half = n * (n + 1) // 4
    pmf = np.zeros(half + 1)  # P(W+ = w), built up one rank at a time: rank r adds r or not
    pmf[0] = 1.0
    for r in range(1, n + 1):
        if r <= half:
            pmf[r:] += pmf[:-r].copy()
        pmf *= 0.5
    below = np.flatnonzero(np.cumsum(pmf) <= (1 - CONFIDENCE) / 2 * (1 + 1e-12))
    return int(below[-1]) + 1 if below.size else 0


def _approximate_cut(n: int) -> int:
    """`_signed_rank_cut` from the normal approximation with the Cornish-Fisher term for W+'s
    fourth cumulant, -sum(r**4) / 8 (W+ is a sum of independent r * Bernoulli(1/2))."""
    var = n * (n + 1) * (2 * n + 1) / 24.0
    kappa4 = -n * (n + 1) * (2 * n + 1) * (3 * n * n + 3 * n - 1) / 240.0
    z = float(stats.norm.ppf((1 - CONFIDENCE) / 2))
    z += (z ** 3 - 3 * z) * kappa4 / (24.0 * var ** 2)
    return max(0, math.floor(n * (n + 1) / 4 - 0.5 + z * math.sqrt(var)) + 1)


def _walsh_average(d: np.ndarray, k: int) -> float:
    """The k-th smallest (from 1) of the Walsh averages (d_i + d_j) / 2, i <= j, of sorted `d`,
    found without listing all n(n + 1) / 2 of them: bisection on the pair sum, counting the
    pairs at or below it, then taking the smallest pair above the last sum counted short."""
    first = np.arange(d.size)

    def at_most(total: float) -> int:
        return int(np.maximum(np.searchsorted(d, total - d, side="right") - first, 0).sum())

    low, high = 2 * d[0], 2 * d[-1]
    if at_most(low) >= k:
        return float(d[0])
    for _ in range(200):  # invariant: at_most(low) < k <= at_most(high)
        mid = (low + high) / 2
        if not low < mid < high:
            break
        if at_most(mid) >= k:
            high = mid
        else:
            low = mid
    partner = np.maximum(np.searchsorted(d, low - d, side="right"), first)
    has = partner < d.size
    return float(np.min((d[has] + d[partner[has]]) / 2))


def _wilcoxon_z(diff: np.ndarray) -> tuple[float, float]:
    """Wilcoxon signed-rank test: Z from the normal approximation (tie-corrected, as SPSS
    computes it, but signed: positive when the differences are) and its two-sided p, exact
    below EXACT_BELOW non-zero differences."""
    nonzero = diff[diff != 0]
    n = nonzero.size
    ranks = stats.rankdata(np.abs(nonzero))
    w_plus = float(ranks[nonzero > 0].sum())
    mean = n * (n + 1) / 4.0
    _, counts = np.unique(ranks, return_counts=True)
    var = n * (n + 1) * (2 * n + 1) / 24.0 - float((counts**3 - counts).sum()) / 48.0
    z = (w_plus - mean) / math.sqrt(var) if var > 0 else 0.0
    if n < EXACT_BELOW:
        return z, _exact_signed_rank_p(ranks, w_plus)
    approx = stats.wilcoxon(diff, zero_method="wilcox", correction=False, method="approx")
    return z, float(approx.pvalue)


def _exact_signed_rank_p(ranks: np.ndarray, w_plus: float) -> float:
    """The share of the 2**n sign patterns of `ranks` whose W+ lies at least as far from its
    mean as `w_plus` does: the two-sided p under the null (each sign equally likely)."""
    doubled = np.rint(2 * ranks).astype(np.int64)  # mid-ranks are halves: count in integers
    signs = (np.arange(2 ** doubled.size)[:, None] >> np.arange(doubled.size)) & 1
    spread = np.abs(2 * (signs @ doubled) - doubled.sum())
    return float(np.mean(spread >= abs(round(4 * w_plus) - doubled.sum())))

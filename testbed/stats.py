"""Pairwise comparison of two estimators over the same trials, as in the MLOII paper's Table 1.

The paired differences are checked for normality with Shapiro-Wilk; if normal (p >= .05) a
paired t-test is used (reported as t(df)), otherwise the Wilcoxon signed-rank test (reported
as Z, from the normal approximation).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
from scipy import stats

ALPHA_NORMAL = 0.05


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

    def as_dict(self) -> dict:
        return asdict(self)

    def statistic_text(self) -> str:
        """The statistic as the paper prints it: t(19) = -13.83 or Z = -2.20."""
        if self.statistic is None:
            return "-"
        if self.test == "paired-t":
            return f"t({self.df}) = {self.statistic:.3f}"
        return f"Z = {self.statistic:.3f}"

    def p_text(self) -> str:
        if self.p is None:
            return "-"
        if self.p < 0.001:
            return f"p < .001 {self.stars}"
        digits = 3 if round(self.p, 3) not in (0.01, 0.05) else 4  # .0103 is *, .0098 is **
        return f"p = {self.p:.{digits}f} {self.stars}".replace("0.", ".", 1)


def stars(p: float | None) -> str:
    """Significance marks: N.S., * < .05, ** < .01, *** < .001."""
    if p is None or not math.isfinite(p) or p >= 0.05:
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
    diff = x - y
    n = diff.size
    if n < 3 or np.allclose(diff, diff[0] if n else 0.0, rtol=0.0, atol=1e-12):
        # Shapiro-Wilk needs 3 values, and no test says anything about identical differences.
        return PairedTest(a, b, metric, None, "none", None, None, None if n < 3 else 1.0, "N.S.")
    normality_p = float(stats.shapiro(diff).pvalue)
    if normality_p >= ALPHA_NORMAL:
        result = stats.ttest_rel(x, y)
        return PairedTest(a, b, metric, normality_p, "paired-t", float(result.statistic), n - 1,
                          float(result.pvalue), stars(float(result.pvalue)))
    z, p = _wilcoxon_z(diff)
    return PairedTest(a, b, metric, normality_p, "wilcoxon", z, None, p, stars(p))


def _wilcoxon_z(diff: np.ndarray) -> tuple[float, float]:
    """Wilcoxon signed-rank test: Z from the normal approximation (as SPSS reports it) and p."""
    result = stats.wilcoxon(diff, zero_method="wilcox", correction=False, method="approx")
    nonzero = diff[diff != 0]
    n = nonzero.size
    ranks = stats.rankdata(np.abs(nonzero))
    w_plus = float(ranks[nonzero > 0].sum())
    mean = n * (n + 1) / 4.0
    _, counts = np.unique(ranks, return_counts=True)
    var = n * (n + 1) * (2 * n + 1) / 24.0 - float((counts**3 - counts).sum()) / 48.0
    z = (w_plus - mean) / math.sqrt(var) if var > 0 else 0.0
    return z, float(result.pvalue)

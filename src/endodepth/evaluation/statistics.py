"""Statistics at the level of the training run: intervals over folds, paired tests of runs, Holm.

A training run (a fold, a method, a seed) is the unit: its frames share one model, one video
and one scale, so they are averaged first (``endodepth.evaluation.study.run_table``) and never
counted as samples. What is compared here are runs:

- :func:`t_interval`: the mean of fold-level values with its Student t interval;
- :func:`paired_t`: a paired t-test of differences (one per fold) with the t interval of
  their mean: the same quantity as the test;
- :func:`signed_rank`: the Wilcoxon signed-rank test of differences (one per fold and seed)
  with the Hodges-Lehmann estimate and its exact distribution-free interval: the median of the
  Walsh averages and the order statistics of them that the signed-rank distribution gives;
- :func:`holm`: Holm's step-down adjustment of a family of p-values (family-wise error).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import stats

__all__ = ["Test", "holm", "paired_t", "signed_rank", "signed_rank_counts", "t_interval"]


@dataclass(frozen=True)
class Test:
    """One test with an interval of the quantity it tests: ``estimate`` and ``low``, ``high``
    (the ``level`` interval), ``p_value`` (two-sided), ``n`` differences; ``test`` names it."""

    test: str
    n: int
    estimate: float
    low: float
    high: float
    p_value: float


def t_interval(values: np.ndarray, level: float = 0.95) -> tuple[float, float, float]:
    """Mean of ``values: (N,)`` and its two-sided Student t interval (NaN bounds for N < 2)."""
    values = np.asarray(values, dtype=np.float64)
    mean = float(values.mean()) if len(values) else float("nan")
    if len(values) < 2:
        return mean, float("nan"), float("nan")
    half = stats.t.ppf(0.5 + level / 2, len(values) - 1) * stats.sem(values)
    return mean, float(mean - half), float(mean + half)


def paired_t(differences: np.ndarray, level: float = 0.95) -> Test:
    """Paired t-test that the mean of ``differences: (N,)`` (a - b, one per pair) is 0, with
    the t interval of that mean."""
    differences = np.asarray(differences, dtype=np.float64)
    mean, low, high = t_interval(differences, level)
    p_value = float("nan")
    if len(differences) >= 2 and np.ptp(differences) > 0:
        p_value = float(stats.ttest_1samp(differences, 0.0).pvalue)
    return Test("paired t-test", len(differences), mean, low, high, p_value)


def signed_rank_counts(n: int) -> np.ndarray:
    """Number of sign patterns of ranks 1..n whose positive ranks sum to t, for t = 0 ..
    n(n+1)/2: the exact null distribution of the signed-rank statistic (times 2^n)."""
    counts = np.zeros(n * (n + 1) // 2 + 1, dtype=np.float64)
    counts[0] = 1.0
    for rank in range(1, n + 1):
        counts[rank:] = counts[rank:] + counts[:-rank].copy()
    return counts


def signed_rank(differences: np.ndarray, level: float = 0.95) -> Test:
    """Wilcoxon signed-rank test that ``differences: (N,)`` are centred on 0 (scipy, exact for
    small N without ties), with the Hodges-Lehmann estimate (median of the N(N+1)/2 Walsh
    averages (d_i + d_j) / 2, i <= j) and its distribution-free interval: the Walsh averages of
    order k and M + 1 - k (1-based, of M), where k - 1 is the largest t with P(T+ <= t) <=
    (1 - level) / 2 under the exact null distribution (Hollander and Wolfe, Nonparametric
    Statistical Methods); no interval (NaN) when N is too small for any (N <= 5 at 95 %).
    """
    d = np.asarray(differences, dtype=np.float64)
    n = len(d)
    if n < 2 or not np.any(d != 0):
        estimate = float(np.median(d)) if n else float("nan")
        return Test("Wilcoxon signed-rank", n, estimate, float("nan"), float("nan"), float("nan"))
    i, j = np.triu_indices(n)
    walsh = np.sort((d[i] + d[j]) / 2)
    cumulative = np.cumsum(signed_rank_counts(n)) / 2.0**n
    k = int(np.sum(cumulative <= (1 - level) / 2))  # k of the docstring
    low, high = (walsh[k - 1], walsh[len(walsh) - k]) if k else (np.nan, np.nan)
    p_value = float(stats.wilcoxon(d).pvalue)
    return Test(
        "Wilcoxon signed-rank", n, float(np.median(walsh)), float(low), float(high), p_value
    )


def holm(p_values: np.ndarray) -> np.ndarray:
    """Holm's step-down adjusted p-values of one family (NaN entries are not in the family):
    the k-th smallest of m is multiplied by m - k + 1, made monotone, capped at 1."""
    p = np.asarray(p_values, dtype=np.float64)
    adjusted = np.full(len(p), np.nan)
    present = np.flatnonzero(~np.isnan(p))
    order = present[np.argsort(p[present], kind="stable")]
    m = len(order)
    running = 0.0
    for k, index in enumerate(order):
        running = max(running, min(1.0, (m - k) * p[index]))
        adjusted[index] = running
    return adjusted

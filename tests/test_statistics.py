"""The run-level statistics against independent references: scipy, brute-force enumeration,
textbook critical values and Holm's closed-testing definition."""

import itertools

import numpy as np
import pytest
from scipy import stats

from endodepth.evaluation.statistics import (
    holm,
    paired_t,
    signed_rank,
    signed_rank_counts,
    t_interval,
)


def brute_force_counts(n: int) -> np.ndarray:
    """Sum of the positive ranks of each of the 2^n sign patterns of ranks 1..n, counted."""
    counts = np.zeros(n * (n + 1) // 2 + 1)
    for signs in itertools.product((False, True), repeat=n):
        counts[
            sum(rank for rank, positive in zip(range(1, n + 1), signs, strict=True) if positive)
        ] += 1
    return counts


def walsh_averages(d: np.ndarray) -> np.ndarray:
    """The n(n+1)/2 averages (d_i + d_j) / 2, i <= j, sorted, by a double loop."""
    n = len(d)
    return np.sort([(d[i] + d[j]) / 2 for i in range(n) for j in range(i, n)])


# Holm


def test_holm_hand_computed():
    # Sorted 0.01, 0.03, 0.04 times 3, 2, 1: 0.03, 0.06, 0.04, made monotone: 0.06.
    np.testing.assert_allclose(holm(np.array([0.01, 0.04, 0.03])), [0.03, 0.06, 0.06])


def test_holm_leaves_nan_out_of_the_family_and_caps_at_one():
    adjusted = holm(np.array([0.01, np.nan, 0.04, 0.03]))
    np.testing.assert_allclose(adjusted, [0.03, np.nan, 0.06, 0.06])  # m = 3, not 4
    np.testing.assert_allclose(holm(np.array([0.5, 0.6])), [1.0, 1.0])
    assert holm(np.array([])).shape == (0,)
    assert np.isnan(holm(np.array([np.nan, np.nan]))).all()
    np.testing.assert_allclose(holm(np.array([0.2])), [0.2])  # a family of one: unchanged


def test_holm_is_closed_testing_with_bonferroni():
    # Holm's adjusted p of H_i: the largest Bonferroni p, min(1, |S| min_S p), over every
    # intersection S of hypotheses that contains i (Marcus, Peritz and Gabriel's closure).
    rng = np.random.default_rng(0)
    for _ in range(50):
        p = rng.uniform(0, 0.2, 6) ** rng.uniform(0.5, 3)
        p[rng.integers(6)] = p[rng.integers(6)]  # ties too
        expected = [
            max(
                min(1.0, len(s) * p[list(s)].min())
                for size in range(1, 7)
                for s in itertools.combinations(range(6), size)
                if i in s
            )
            for i in range(6)
        ]
        np.testing.assert_allclose(holm(p), expected, rtol=1e-12)


def test_holm_matches_statsmodels():
    multitest = pytest.importorskip("statsmodels.stats.multitest")
    rng = np.random.default_rng(1)
    for m in (1, 2, 5, 12):
        p = rng.uniform(0, 0.3, m)
        expected = multitest.multipletests(p, method="holm")[1]
        np.testing.assert_allclose(holm(p), expected, rtol=1e-12)


# t interval and paired t-test


@pytest.mark.parametrize("level", [0.95, 0.90, 0.99])
@pytest.mark.parametrize("n", [2, 3, 7, 30])
def test_t_interval_matches_scipy(n, level):
    values = np.random.default_rng(n).normal(0.2, 0.05, n)
    mean, low, high = t_interval(values, level)
    expected = stats.t.interval(level, n - 1, loc=values.mean(), scale=stats.sem(values))
    assert mean == pytest.approx(values.mean())
    assert (low, high) == pytest.approx(expected, rel=1e-12)


def test_t_interval_under_two_values():
    mean, low, high = t_interval(np.array([0.3]))
    assert mean == 0.3 and np.isnan(low) and np.isnan(high)
    assert np.isnan(t_interval(np.array([]))).all()


def test_paired_t_matches_scipy_ttest_rel():
    rng = np.random.default_rng(2)
    a = rng.normal(0.20, 0.03, 6)
    b = a + rng.normal(0.02, 0.02, 6)
    test = paired_t(a - b)
    reference = stats.ttest_rel(a, b)
    assert test.test == "paired t-test" and test.n == 6
    assert test.p_value == pytest.approx(reference.pvalue, rel=1e-10)
    assert test.estimate == pytest.approx(np.mean(a - b))
    interval = reference.confidence_interval(0.95)
    assert (test.low, test.high) == pytest.approx((interval.low, interval.high), rel=1e-10)
    narrow = paired_t(a - b, level=0.80)
    assert test.low < narrow.low < narrow.high < test.high


def test_paired_t_without_a_spread_has_no_p_value():
    one = paired_t(np.array([0.1]))
    assert one.n == 1 and one.estimate == pytest.approx(0.1)
    assert np.isnan([one.low, one.high, one.p_value]).all()
    assert np.isnan(paired_t(np.array([])).p_value)
    assert np.isnan(paired_t(np.zeros(4)).p_value)  # identical pairs: nothing to test


# Wilcoxon signed-rank with the Hodges-Lehmann estimate and interval


@pytest.mark.parametrize("n", range(1, 11))
def test_signed_rank_counts_enumerate_the_sign_patterns(n):
    counts = signed_rank_counts(n)
    np.testing.assert_array_equal(counts, brute_force_counts(n))
    assert counts.sum() == 2**n
    np.testing.assert_array_equal(counts, counts[::-1])  # T+ and T- share the null


def test_signed_rank_p_value_matches_scipy_and_the_exact_null():
    rng = np.random.default_rng(3)
    for n in (6, 8, 12):
        d = rng.normal(0.05, 0.1, n)
        test = signed_rank(d)
        assert test.test == "Wilcoxon signed-rank" and test.n == n
        assert test.p_value == pytest.approx(stats.wilcoxon(d).pvalue, rel=1e-12)
        # Exact two-sided p from the enumerated null: 2 min(P(T+ <= t), P(T+ >= t)).
        ranks = stats.rankdata(np.abs(d))
        t = int(ranks[d > 0].sum())
        null = brute_force_counts(n) / 2**n
        exact = min(1.0, 2 * min(null[: t + 1].sum(), null[t:].sum()))
        assert test.p_value == pytest.approx(exact, rel=1e-12)


def test_hodges_lehmann_is_the_median_of_the_walsh_averages():
    rng = np.random.default_rng(4)
    for n in (2, 3, 4, 9, 10):
        d = rng.exponential(0.1, n) - 0.05
        assert signed_rank(d).estimate == pytest.approx(np.median(walsh_averages(d)))


def test_hodges_lehmann_interval_at_n_15_is_the_26th_and_95th_walsh_average():
    # Hollander and Wolfe, Table A.4: n = 15, P(T+ >= 95) = 0.024, so the 95 % interval runs
    # from the (120 + 1 - 95) = 26th to the 95th of the 120 ordered Walsh averages.
    null = brute_force_counts(15) / 2**15
    assert null[:26].sum() <= 0.025 < null[:27].sum()  # P(T+ <= 25) <= 0.025 < P(T+ <= 26)
    d = np.random.default_rng(5).normal(0.1, 0.2, 15)
    walsh = walsh_averages(d)
    assert len(walsh) == 120
    test = signed_rank(d)
    assert (test.low, test.high) == (pytest.approx(walsh[25]), pytest.approx(walsh[94]))
    assert test.low <= test.estimate <= test.high


def test_hodges_lehmann_interval_at_other_levels():
    # n = 10 at 90 %: critical value 10 (P(T+ <= 10) = 0.042), the 11th and 45th of 55;
    # n = 6 at 95 %: P(T+ = 0) = 1/64, the smallest and largest Walsh average (min, max of d).
    d = np.random.default_rng(6).normal(0.0, 1.0, 10)
    walsh = walsh_averages(d)
    test = signed_rank(d, level=0.90)
    assert (test.low, test.high) == (pytest.approx(walsh[10]), pytest.approx(walsh[44]))
    six = np.array([0.3, -0.1, 0.2, 0.5, 0.05, 0.4])
    test = signed_rank(six)
    assert (test.low, test.high) == (pytest.approx(-0.1), pytest.approx(0.5))


def test_hodges_lehmann_interval_covers_the_centre_95_percent_of_the_time():
    # Exact for any continuous symmetric distribution: 1 - 2 P(T+ <= 13) = 0.9575 at n = 12.
    rng = np.random.default_rng(7)
    centre, draws = 0.3, 2000
    covered = 0
    for _ in range(draws):
        test = signed_rank(rng.normal(centre, 1.0, 12))
        covered += test.low <= centre <= test.high
    assert 0.93 <= covered / draws <= 0.97


def test_signed_rank_without_enough_differences_is_nan():
    empty = signed_rank(np.array([]))
    assert empty.n == 0 and np.isnan([empty.estimate, empty.low, empty.high, empty.p_value]).all()
    one = signed_rank(np.array([0.2]))
    assert one.n == 1 and one.estimate == pytest.approx(0.2)
    assert np.isnan([one.low, one.high, one.p_value]).all()
    zeros = signed_rank(np.zeros(6))
    assert zeros.n == 6 and zeros.estimate == 0.0
    assert np.isnan([zeros.low, zeros.high, zeros.p_value]).all()
    # n = 5 at 95 %: P(T+ = 0) = 1/32 > 0.025, no interval, yet a p-value and an estimate.
    five = np.array([0.1, 0.2, 0.3, 0.4, 0.5])
    test = signed_rank(five)
    assert np.isnan(test.low) and np.isnan(test.high)
    assert test.p_value == pytest.approx(2 / 32)
    assert test.estimate == pytest.approx(np.median(walsh_averages(five)))

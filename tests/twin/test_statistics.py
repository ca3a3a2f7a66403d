"""The study's and identify's interval arithmetic: the order-statistic interval of a median covers
the population median as often as it says, on a heavy-tailed and on a two-moded distribution, and
the rank p-value of an exchangeable draw is uniform enough for its stated false-failure rate."""

from __future__ import annotations

import numpy as np
import pytest

from orchard_hil.twin.statistics import median_interval, rank_p_value


@pytest.mark.parametrize("n", [8, 12])
def test_the_median_interval_covers_as_stated(n: int) -> None:
    rng = np.random.default_rng(7)
    trials = 4000
    # lognormal (median 1) and a two-moded mix like the heading RMS (30 % near 0.05, 70 % near 0.4)
    heavy = rng.lognormal(0.0, 1.0, (trials, n))
    mode = rng.random((trials, n)) < 0.3
    mixed = np.where(mode, rng.normal(0.05, 0.01, (trials, n)), rng.normal(0.4, 0.05, (trials, n)))
    for draws, truth in ((heavy, 1.0), (mixed, None)):
        if truth is None:  # the mixture's median, by a large sample
            big = np.where(
                rng.random(200_000) < 0.3, rng.normal(0.05, 0.01, 200_000), rng.normal(0.4, 0.05, 200_000)
            )
            truth = float(np.median(big))
        iv = median_interval(draws[0], 0.90)
        stated, k = iv.coverage, 1 + int(np.searchsorted(np.sort(draws[0]), iv.lo))
        ordered = np.sort(draws, axis=1)
        assert stated >= 0.90 and iv.n == n and (iv.lo, iv.hi) == (ordered[0, k - 1], ordered[0, n - k])
        for row in range(1, 30):  # the same order statistics on other samples
            other = median_interval(draws[row], 0.90)
            assert (other.lo, other.hi, other.coverage) == (ordered[row, k - 1], ordered[row, n - k], stated)
        hit = float(np.mean((ordered[:, k - 1] <= truth) & (truth <= ordered[:, n - k])))
        assert abs(hit - stated) < 4 * np.sqrt(stated * (1 - stated) / trials), (hit, stated)


def test_a_rank_p_value_check_fails_falsely_at_most_alpha() -> None:
    rng = np.random.default_rng(8)
    n, trials, alpha = 19, 4000, 0.1  # 19 others: the smallest p is 2 / 20 = alpha
    p = np.array([rank_p_value(rng.standard_cauchy(), rng.standard_cauchy(n)) for _ in range(trials)])
    rate = float(np.mean(p <= alpha))
    assert rate <= alpha + 4 * np.sqrt(alpha * (1 - alpha) / trials)
    assert rate > alpha / 2  # and it does fail: the check is not vacuous
    assert rank_p_value(5.0, [1.0, 2.0, 3.0]) == pytest.approx(0.5)  # 3 others: never below 0.5

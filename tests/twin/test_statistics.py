"""The study's and identify's interval arithmetic: the order-statistic interval of a median covers
the population median as often as it says, on a heavy-tailed and on a two-moded distribution, and
the rank p-value of an exchangeable draw is uniform enough for its stated false-failure rate."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from orchard_hil.trajectory.bypass import bypass
from orchard_hil.twin.statistics import (
    distribution_test,
    heading_phases,
    ks_exact_p,
    median_interval,
    rank_p_value,
    stop_ramp_start,
)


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


@pytest.mark.parametrize(("n", "m"), [(8, 12), (5, 5), (3, 7)])
def test_the_exact_ks_p_value_is_scipys_and_the_critical_d_is_the_first_rejected(n: int, m: int) -> None:
    rng = np.random.default_rng(n * m)
    for _ in range(20):
        a, b = rng.normal(size=n), rng.normal(0.7, 1.0, size=m)
        res = stats.ks_2samp(a, b, method="exact")
        assert ks_exact_p(float(res.statistic), n, m) == pytest.approx(float(res.pvalue), abs=1e-9)
        test = distribution_test(a, b)
        assert test.rejected == (float(res.pvalue) < 0.05)
        assert test.rejected == (test.d >= test.critical - 1e-12)


def test_the_heading_split_puts_a_turn_round_at_the_end_in_the_deceleration() -> None:
    t = np.arange(0.0, 20.0, 0.01)
    e = 0.05 * np.sin(t)
    e[t >= 19.5] = np.pi - 0.1  # the reference turned round in the last 0.5 s
    p = heading_phases(t, e, (4.0, 20.0), 18.0)
    assert p.reversed
    assert p.cruise_rms == pytest.approx(float(np.sqrt(np.mean(e[(t >= 4) & (t < 18)] ** 2))))
    assert p.stop_share > 0.95
    calm = heading_phases(t, 0.05 * np.sin(t), (4.0, 20.0), 18.0)
    assert not calm.reversed and calm.stop_share < 0.2


def test_the_final_deceleration_starts_where_the_reference_leaves_its_cruise_speed() -> None:
    trajectory = bypass(
        start=(1.0, 1.0), rows=2, row_length=6.0, row_spacing=2.0, speed=0.8, acceleration=0.5
    )
    t = np.arange(0.0, trajectory.duration + 0.005, 0.01)
    stop = stop_ramp_start(t, [trajectory.sample(float(x)).v for x in t])
    # speed 0.8 m/s falls at 0.5 m/s^2 to rest in 1.6 s; 1 % of 0.8 m/s below cruise is 16 ms in
    assert trajectory.duration - 1.6 <= stop <= trajectory.duration - 1.6 + 0.03

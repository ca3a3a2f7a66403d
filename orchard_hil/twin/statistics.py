"""What a twin takes from a logged session, as pure math: numbers in, numbers out, no I/O, no clock.

- :func:`white_noise_std`: the standard deviation of white measurement noise riding on a smooth
  signal, from second differences (a smooth signal's second difference is nearly zero; white noise
  of std sigma gives second differences of std sqrt(6) sigma), made robust with the median absolute
  deviation;
- :func:`yaw_rate_residual`: what the chassis model does not explain of the gyro: the measured yaw
  rate, unscaled and unbiased, minus the ICR kinematics' yaw rate of the measured wheel speeds
  (docs/CHASSIS_MODEL.md Eq. (C1): w = (1 - turn_slip) (v_r - v_l) / (chi L));
- :func:`speed_residual`: what it does not explain of the forward speed: the receiver's speed over
  ground against Eq. (C1)'s v_x = (v_r + v_l) / 2 of the measured wheel speeds (slip, grade and
  roughness the encoders do not see);
- :func:`lowpass`: a zero-phase Butterworth low-pass (scipy.signal) of an irregularly sampled
  signal, resampled on a uniform grid first;
- :func:`tracking_scores`: the figures ``emulate --check`` scores, from arrays;
- :func:`median_interval`: the distribution-free (order-statistic) confidence interval of a median,
  and :func:`rank_p_value`: where one draw falls among the twin's, for a check with a stated
  false-failure probability.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from scipy import signal

from orchard_hil.metrics import project_onto_path

#: MAD of a standard normal: std = MAD_TO_STD * median(|x - median(x)|)
MAD_TO_STD = 1.482602218505602


def robust_std(x: ArrayLike) -> float:
    """The standard deviation of ``x`` from its median absolute deviation (NaN for no data)."""
    a = np.asarray(x, dtype=np.float64)
    a = a[np.isfinite(a)]
    if a.size == 0:
        return math.nan
    return float(MAD_TO_STD * np.median(np.abs(a - np.median(a))))


def white_noise_std(x: ArrayLike) -> float:
    """The std of the white noise on a smooth, evenly sampled signal ``x``: robust_std(d2 x) / sqrt(6)."""
    a = np.asarray(x, dtype=np.float64)
    if a.size < 5:
        return math.nan
    return robust_std(np.diff(a, 2)) / math.sqrt(6.0)


def sample_rate(t: ArrayLike) -> float:
    """[Hz] the rate of samples at arrival times ``t`` [s]: samples per second over their span (not a
    median interval, which a jittery link's bunched arrivals bias; NaN for fewer than 2)."""
    a = np.asarray(t, dtype=np.float64)
    if a.size < 2 or not a[-1] > a[0]:
        return math.nan
    return float((a.size - 1) / (a[-1] - a[0]))


def model_yaw_rate(
    v_left: ArrayLike, v_right: ArrayLike, track_width: float, track_width_factor: float, turn_slip: float
) -> np.ndarray:
    """Eq. (C1): the yaw rate [rad/s] the ICR kinematics give for wheel speeds [m/s]."""
    vl = np.asarray(v_left, dtype=np.float64)
    vr = np.asarray(v_right, dtype=np.float64)
    return (1.0 - turn_slip) * (vr - vl) / (track_width_factor * track_width)


def yaw_rate_residual(
    t_gyro: ArrayLike,
    gyro: ArrayLike,
    t_wheels: ArrayLike,
    model_w: ArrayLike,
    *,
    scale: float = 1.0,
    bias: float = 0.0,
) -> np.ndarray:
    """(gyro - bias) / scale - the model's yaw rate (linearly interpolated to the gyro times) [rad/s].

    Both times are arrival times on the host's clock; the wheel speeds' own half-period of averaging
    is a small lag left in the residual."""
    tg = np.asarray(t_gyro, dtype=np.float64)
    g = np.asarray(gyro, dtype=np.float64)
    w = np.interp(tg, np.asarray(t_wheels, dtype=np.float64), np.asarray(model_w, dtype=np.float64))
    return (g - bias) / scale - w


def speed_residual(
    t_gnss: ArrayLike,
    speed: ArrayLike,
    t_wheels: ArrayLike,
    model_v: ArrayLike,
    *,
    lag: float = 0.0,
) -> np.ndarray:
    """The receiver's speed over ground (RMC) less the chassis model's forward speed (Eq. (C1):
    v_x = (v_r + v_l) / 2 of the measured wheel speeds) at the receiver's times [m/s].

    The receiver's speed is unsigned: it takes the sign of the wheels' (a reversing robot). A wheel
    sample arriving at t measured the wheels ``lag`` [s] earlier (its telemetry latency and half its
    averaging period), so the wheels are read at t + lag."""
    tg = np.asarray(t_gnss, dtype=np.float64)
    v = np.interp(tg + lag, np.asarray(t_wheels, dtype=np.float64), np.asarray(model_v, dtype=np.float64))
    sign = np.where(v < 0.0, -1.0, 1.0)
    return sign * np.asarray(speed, dtype=np.float64) - v


def lowpass(t: ArrayLike, x: ArrayLike, cutoff: float) -> tuple[np.ndarray, np.ndarray]:
    """``x`` at times ``t`` resampled on a uniform grid at its median rate and low-passed with a
    zero-phase 2nd-order Butterworth of corner ``cutoff`` [Hz]. Returns (grid times, filtered)."""
    ta = np.asarray(t, dtype=np.float64)
    xa = np.asarray(x, dtype=np.float64)
    keep = np.isfinite(ta) & np.isfinite(xa)
    ta, xa = ta[keep], xa[keep]
    rate = sample_rate(ta)
    if not math.isfinite(rate) or ta.size < 16:
        return ta, np.zeros_like(xa)
    grid = ta[0] + np.arange(int(math.floor((ta[-1] - ta[0]) * rate + 1e-6)) + 1) / rate
    uniform = np.interp(grid, ta, xa)
    nyquist = 0.5 * rate
    if cutoff >= nyquist or grid.size < 16:
        return grid, uniform
    sos = signal.butter(2, cutoff / nyquist, output="sos")
    return grid, signal.sosfiltfilt(sos, uniform)


@dataclass(frozen=True)
class TrackingScores:
    """The figures of one run over its scored window (``emulate --check``'s definitions).

    ``cross_track_rms``: of the host's own cross-track error (``/control/tracking``), as a logged
    session has it; ``true_cross_track_rms`` / ``max``: the true pose's distance to the reference
    path (a twin or an emulator run only, NaN otherwise); ``heading_rms``: of theta_e."""

    cross_track_rms: float  # [m]
    heading_rms: float  # [rad]
    true_cross_track_rms: float  # [m]
    true_cross_track_max: float  # [m]
    final_position_error: float  # [m] true if known, else the estimate's
    tracked: float  # [s] length of the scored window


def rms(x: ArrayLike) -> float:
    a = np.asarray(x, dtype=np.float64)
    return float(np.sqrt(np.mean(a * a))) if a.size else math.nan


def tracking_scores(
    t: ArrayLike,
    cross_track: ArrayLike,
    theta_e: ArrayLike,
    window: tuple[float, float],
    *,
    truth_t: ArrayLike | None = None,
    truth_xy: ArrayLike | None = None,
    path: np.ndarray | None = None,
    final_error: float = math.nan,
) -> TrackingScores:
    """Score ``cross_track`` [m] and ``theta_e`` [rad] at tick times ``t`` [s] inside ``window`` =
    (start, end) [s]; the true pose (``truth_t``, ``truth_xy`` (N, 2)) against ``path`` when given."""
    ta = np.asarray(t, dtype=np.float64)
    start, end = window
    sel = (ta >= start) & (ta <= end)
    xt = np.asarray(cross_track, dtype=np.float64)[sel]
    he = np.asarray(theta_e, dtype=np.float64)[sel]
    true_rms = true_max = math.nan
    if truth_t is not None and truth_xy is not None and path is not None:
        tt = np.asarray(truth_t, dtype=np.float64)
        xy = np.asarray(truth_xy, dtype=np.float64)
        scored = (tt >= start) & (tt <= end)
        if scored.any():
            d = np.abs(project_onto_path(path, xy[scored])[1])
            true_rms, true_max = rms(d), float(d.max())
    return TrackingScores(rms(xt), rms(he), true_rms, true_max, final_error, max(0.0, end - start))


__all__ = [
    "MAD_TO_STD",
    "TrackingScores",
    "lowpass",
    "model_yaw_rate",
    "rms",
    "robust_std",
    "sample_rate",
    "speed_residual",
    "tracking_scores",
    "white_noise_std",
    "yaw_rate_residual",
]


@dataclass(frozen=True)
class MedianInterval:
    """A sample median with its distribution-free confidence interval."""

    median: float
    lo: float
    hi: float
    coverage: float  # [1] the interval's exact coverage of the population median
    n: int


def median_interval(x: ArrayLike, coverage: float = 0.90) -> MedianInterval:
    """The median of ``x`` and the order-statistic interval [x_(k), x_(n+1-k)] that covers the
    population median with probability 1 - 2 P(Bin(n, 1/2) <= k - 1), whatever the distribution
    (continuous; heavy tails and two modes included): the narrowest such interval whose coverage is
    at least ``coverage``. Fewer than the samples that can reach ``coverage`` give the full range
    with its (lower) coverage stated."""
    from scipy.stats import binom

    a = np.sort(np.asarray(x, dtype=np.float64)[np.isfinite(np.asarray(x, dtype=np.float64))])
    n = int(a.size)
    if n == 0:
        return MedianInterval(math.nan, math.nan, math.nan, 0.0, 0)
    k = 1
    while k + 1 <= (n + 1) // 2 and 1.0 - 2.0 * float(binom.cdf(k, n, 0.5)) >= coverage:
        k += 1
    cover = 1.0 - 2.0 * float(binom.cdf(k - 1, n, 0.5))
    return MedianInterval(float(np.median(a)), float(a[k - 1]), float(a[n - k]), cover, n)


def rank_p_value(draw: float, others: ArrayLike) -> float:
    """Two-sided rank p-value of one ``draw`` among ``others`` drawn from the same distribution:
    with r of the n others below it, min(r + 1, n - r + 1) / (n + 1) times 2 (capped at 1). If the
    draw is exchangeable with the others, P(p <= alpha) <= alpha: a check that fails when p <= alpha
    fails falsely with probability at most alpha, whatever the distribution's tails."""
    a = np.asarray(others, dtype=np.float64)
    n = int(a.size)
    below = int(np.sum(a < draw))
    return min(1.0, 2.0 * min(below + 1, n - below + 1) / (n + 1))


# -- where a run's heading error comes from, and comparing two runs' distributions ---------------------


def stop_ramp_start(t: ArrayLike, speed: ArrayLike, fraction: float = 0.99) -> float:
    """The trajectory time [s] its final deceleration to rest begins: the last sample at which the
    reference speed ``speed`` [m/s] (at times ``t`` [s]) is still ``fraction`` of its peak. A
    property of the trajectory alone, the same for every controller config run on it."""
    tt, v = np.asarray(t, dtype=np.float64), np.abs(np.asarray(speed, dtype=np.float64))
    if tt.size == 0:
        return math.nan
    at_peak = np.nonzero(v >= fraction * float(np.max(v)))[0]
    return float(tt[at_peak[-1]])


@dataclass(frozen=True)
class HeadingPhases:
    """Where a run's heading error RMS comes from (``emulate --check``'s window split in two).

    cruise_rms [rad]: the heading error RMS from the window's start to the trajectory's final
    deceleration (:func:`stop_ramp_start`); stop_share [-]: the fraction of the whole window's squared
    heading error inside that deceleration; reversed: some |theta_e| > pi/2 in the window (the
    reference direction (u1, u2) of CONTROL_LAW.md Eq. (9) turned round: the robot ahead of a
    reference coming to rest)."""

    cruise_rms: float
    stop_share: float
    reversed: bool


def heading_phases(
    t: ArrayLike, theta_e: ArrayLike, window: tuple[float, float], stop: float
) -> HeadingPhases:
    """:class:`HeadingPhases` of heading errors ``theta_e`` [rad] at times ``t`` [s], scored over
    ``window`` (as :func:`tracking_scores`), the final deceleration starting at ``stop`` [s] (same
    clock)."""
    tt, e = np.asarray(t, dtype=np.float64), np.asarray(theta_e, dtype=np.float64)
    w = (tt >= window[0]) & (tt <= window[1]) & np.isfinite(e)
    cruise = w & (tt < stop)
    total = float(np.sum(e[w] ** 2))
    share = float(np.sum(e[w & (tt >= stop)] ** 2)) / total if total > 0 else math.nan
    return HeadingPhases(rms(e[cruise]), share, bool(np.any(np.abs(e[w]) > math.pi / 2)))


@dataclass(frozen=True)
class DistributionTest:
    """Two samples' distributions compared: the two-sample Kolmogorov-Smirnov statistic D (largest
    gap between the empirical CDFs) and its exact two-sided p-value; ``critical`` the smallest D the
    test rejects at ``alpha`` for these sample sizes (what it can see at all)."""

    d: float
    p_value: float
    critical: float
    alpha: float

    @property
    def rejected(self) -> bool:
        return self.p_value < self.alpha


def distribution_test(a: ArrayLike, b: ArrayLike, alpha: float = 0.05) -> DistributionTest:
    """Kolmogorov-Smirnov two-sample test of ``a`` against ``b`` (scipy.stats.ks_2samp, exact)."""
    from scipy import stats

    x, y = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    x, y = x[np.isfinite(x)], y[np.isfinite(y)]
    res = stats.ks_2samp(x, y, method="exact")
    n, m = x.size, y.size
    grid = sorted({abs(i / n - j / m) for i in range(n + 1) for j in range(m + 1)} - {0.0})
    critical = next((d for d in grid if ks_exact_p(d, n, m) < alpha), math.nan)
    return DistributionTest(float(res.statistic), float(res.pvalue), critical, alpha)


def ks_exact_p(d: float, n: int, m: int) -> float:
    """The exact two-sided p-value P(D >= d) of the two-sample KS statistic for sizes n, m, by
    counting the lattice paths from (0, 0) to (n, m) that keep |i / n - j / m| < d (Hodges 1957)."""
    eps = 1e-12
    inside = [[abs(i / n - j / m) < d - eps for j in range(m + 1)] for i in range(n + 1)]
    paths = [0.0] * (m + 1)
    for i in range(n + 1):
        for j in range(m + 1):
            if not inside[i][j]:
                paths[j] = 0.0
            elif i or j:
                paths[j] = (paths[j] if i else 0.0) + (paths[j - 1] if j else 0.0)
            else:
                paths[j] = 1.0
    return max(0.0, 1.0 - paths[m] / math.comb(n + m, n))


def fisher_exact(k1: int, n1: int, k2: int, n2: int) -> float:
    """Two-sided p-value of Fisher's exact test that k1 of n1 and k2 of n2 share one proportion."""
    from scipy import stats

    return float(stats.fisher_exact([[k1, n1 - k1], [k2, n2 - k2]]).pvalue)

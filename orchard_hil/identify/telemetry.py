"""The telemetry latency: how late the chassis's frames reach the host, apart from the command's.

The host-seen delay of the side fit (a command to the wheels' response in the odometry) and the
Status counter's round trip are each the sum of the command's way out and the telemetry's way back:
neither splits it. The GNSS receiver does, on its own link: its speed over ground (RMC) is the body's
speed at the epoch, with no chassis telemetry in between, while a wheel-odometry sample arriving at
t measured the mean wheel speed over its period, half a period and the telemetry latency earlier
(Eq. (C1): v_x = (v_r + v_l) / 2). So the shift tau that best lines the wheels' mean speed up with
the receiver's is the telemetry latency plus half the odometry period:

    tau* = argmin_tau  sum_i (s_i - v_w(t_i + tau))^2,   telemetry_latency = tau* - P / 2

fitted with scipy's bounded scalar minimiser; its 95 % interval from the curvature of the cost
(Gauss-Newton: var(tau) = sigma^2 / sum (dv_w/dt)^2, sigma the residual's rms). Without speed
changes (a drive at one speed) the shift is not determined: the estimate says so.

Pure: arrays in, an :class:`~orchard_hil.identify.fit.Estimate` out.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.optimize import minimize_scalar

from orchard_hil.identify.fit import Array, Estimate

#: [s] the shifts searched
MAX_SHIFT = 0.25
#: receiver samples below which the fit is not tried
MIN_SAMPLES = 30
#: [m/s^2] rms acceleration of the wheels over the samples below which the shift is not determined
MIN_ACCEL = 0.05
#: [m/s] the receiver reports no course below this speed: those samples are left out
MIN_SPEED = 0.05


def telemetry_latency(
    gnss_t: Array, speed: Array, odo_t: Array, v_left: Array, v_right: Array, *, window: tuple[float, float]
) -> Estimate:
    """The telemetry latency [s] from the receiver's speed over ground (arrival times ``gnss_t``,
    ``speed`` [m/s], unsigned) and the wheel odometry (arrival times ``odo_t``, speeds [m/s]),
    over the session times ``window`` [s]."""
    name, unit = "telemetry_latency", "s"
    if odo_t.size < 10:
        return Estimate(name, math.nan, math.nan, unit, False, "too little wheel odometry")
    period = float(np.median(np.diff(odo_t)))
    v_w = 0.5 * (v_left + v_right)
    keep = (
        (gnss_t >= window[0] + MAX_SHIFT)
        & (gnss_t <= min(window[1], float(odo_t[-1])) - MAX_SHIFT)
        & (speed >= MIN_SPEED)
        & np.isfinite(speed)
    )
    t, s = gnss_t[keep], speed[keep]
    if t.size < MIN_SAMPLES:
        return Estimate(
            name, math.nan, math.nan, unit, False, "too few speed-over-ground (RMC) samples while driving"
        )
    signed = np.where(np.interp(t, odo_t, v_w) < 0.0, -s, s)

    def cost(tau: float) -> float:
        r = signed - np.interp(t + tau, odo_t, v_w)
        return float(np.dot(r, r))

    def slope_at(q: Array) -> Array:  # dv_w/dt [m/s^2], central differences one period wide
        return (np.interp(q + period, odo_t, v_w) - np.interp(q - period, odo_t, v_w)) / (2.0 * period)

    slope = slope_at(t)
    if float(np.sqrt(np.mean(slope * slope))) < MIN_ACCEL:
        return Estimate(
            name, math.nan, math.nan, unit, False, "the speed never changed: the shift is not determined"
        )
    # a coarse scan first (the cost of interpolated samples is not convex over many periods)
    grid = np.arange(0.0, MAX_SHIFT + 1e-9, 0.5 * period)
    best = float(grid[int(np.argmin([cost(g) for g in grid]))])
    lo, hi = max(0.0, best - period), min(MAX_SHIFT, best + period)
    result = minimize_scalar(cost, bounds=(lo, hi), method="bounded", options={"xatol": 1e-5})
    tau = float(result.x)
    sigma = math.sqrt(cost(tau) / max(t.size - 1, 1))
    slope = slope_at(t + tau)
    half_width = 1.96 * sigma / math.sqrt(max(float(np.dot(slope, slope)), 1e-12))
    # the odometry's own averaging: half its period, and a quantisation of the shift the data
    # cannot resolve below (the odometry's samples are P apart; linear interpolation between them)
    half_width = math.hypot(half_width, 0.1 * period)
    return Estimate(name, tau - 0.5 * period, half_width, unit)


__all__ = ["telemetry_latency"]

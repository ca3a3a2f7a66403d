"""Chassis identification fits: numbers in, numbers out (no I/O, no clock).

The model fitted is the emulator's skid-steer model (docs/CHASSIS_MODEL.md), seen from the host:

- each side (Eq. (C5) and the lag): the firmware turns the drive command (v, w) into wheel setpoints
  u = v -+ w L / 2 (the inverse of Eq. (1) with the geometric L), held until the next command; the
  wheel speed follows g u through a first-order lag tau after a pure delay D; the encoders report
  the mean speed over one odometry period, arriving at the host with the telemetry path's delay
  (counted in D). Fitted per side with ``scipy.optimize.least_squares`` (output error: the model is
  simulated free from the commands, never reset to the measurements);
- the yaw rate (Eq. (C1)): gyro = s_g w + b with w = (v_r - v_l) / (chi L), so the gyro against the
  wheels gives k = s_g / chi and the bias b; the GNSS heading (dual antenna) against the wheels gives
  1 / chi, which separates the two;
- the lateral motion (Eq. (C2), (C3)): the GNSS displacement between epochs, less the forward
  motion, is linear in the ICR offset x_ICR and the skid coefficient.

95 % intervals come from the Jacobian at the optimum: cov = s^2 (J^T J)^-1 with s^2 the residual
variance, inflated by (1 + rho) / (1 - rho) for the lag-1 autocorrelation rho of the residuals (an
effective sample size for correlated residuals). A parameter whose interval is wider than its own
magnitude, or whose direction in J is numerically null, is reported as unidentifiable.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import least_squares

from orchard_hil.errors import OrchardHilError
from orchard_hil.run.roundtrip import age_in_bracket, age_sample

Array = NDArray[np.float64]

#: two-sided 95 % normal quantile
Z95 = 1.959963984540054
#: encoder midpoints averaged per odometry period
_AVERAGE_POINTS = 5


class IdentifyError(OrchardHilError):
    """The log cannot be identified from (too short, no telemetry, nothing excited). One line."""


@dataclass(frozen=True)
class Estimate:
    """One identified parameter: value, 95 % interval half-width, unit, and whether the data
    determine it (``identifiable``; ``why`` when not)."""

    name: str
    value: float
    half_width: float
    unit: str
    identifiable: bool = True
    why: str = ""

    @property
    def low(self) -> float:
        return self.value - self.half_width

    @property
    def high(self) -> float:
        return self.value + self.half_width

    def covers(self, truth: float) -> bool:
        return self.low <= truth <= self.high


@dataclass(frozen=True)
class LeastSquaresFit:
    """A least-squares fit's estimates with what the intervals rest on."""

    estimates: tuple[Estimate, ...]
    residual_rms: float
    n: int
    rho: float  # lag-1 autocorrelation of the residuals
    correlation: Array | None = None  # of the estimates (from the covariance)

    def __getitem__(self, name: str) -> Estimate:
        for e in self.estimates:
            if e.name == name:
                return e
        raise KeyError(name)


def _intervals(
    names: list[str],
    units: list[str],
    x: Array,
    jac: Array,
    residuals: Array,
    relative_limit: float = 1.0,
    absolute_floor: dict[str, float] | None = None,
) -> LeastSquaresFit:
    """Jacobian-based 95 % intervals, corrected for residual autocorrelation; identifiability flags."""
    n, p = jac.shape
    dof = max(n - p, 1)
    s2 = float(residuals @ residuals) / dof
    r = residuals - residuals.mean()
    denom = float(r @ r)
    rho = float(r[:-1] @ r[1:]) / denom if denom > 0 and n > 2 else 0.0
    rho = min(max(rho, 0.0), 0.98)
    inflation = (1.0 + rho) / (1.0 - rho)
    scale = np.sqrt(np.sum(jac * jac, axis=0))
    scale[scale == 0] = 1.0
    js = jac / scale
    _, sv, vt = np.linalg.svd(js, full_matrices=False)
    tol = sv[0] * 1e-8 if sv.size and sv[0] > 0 else 1.0
    null = [vt[i] for i in range(len(sv)) if sv[i] <= tol]
    cov_s = np.linalg.pinv(js.T @ js, rcond=1e-12)
    cov = cov_s / np.outer(scale, scale) * s2 * inflation
    floor = absolute_floor or {}
    estimates = []
    for i, (name, unit) in enumerate(zip(names, units)):
        half = Z95 * math.sqrt(max(float(cov[i, i]), 0.0))
        in_null = any(abs(v[i]) > 0.3 for v in null)
        if float(np.sum(jac[:, i] ** 2)) == 0.0 or in_null:
            estimates.append(Estimate(name, float(x[i]), math.inf, unit, False, "the data do not move it"))
            continue
        magnitude = max(abs(float(x[i])), floor.get(name, 0.0))
        if not math.isfinite(half) or half > relative_limit * magnitude:
            why = f"95 % interval +-{half:.3g} {unit} wider than the value"
            estimates.append(Estimate(name, float(x[i]), half, unit, False, why))
            continue
        estimates.append(Estimate(name, float(x[i]), half, unit))
    rms = math.sqrt(float(residuals @ residuals) / max(n, 1))
    sd = np.sqrt(np.maximum(np.diag(cov), 1e-300))
    return LeastSquaresFit(tuple(estimates), rms, n, rho, cov / np.outer(sd, sd))


# ---- the drive of one side -------------------------------------------------------------------------


@dataclass(frozen=True)
class Commands:
    """Wheel setpoints [m/s] held from each time [s] on (the firmware's zero-order hold)."""

    t: Array
    u: Array


def _evolve(x: Array | float, u: Array | float, dt: Array | float, tau: float, accel: float) -> Array:
    """A rate-limited first-order lag after ``dt`` [s] from ``x`` towards ``u``: it ramps at
    ``accel`` while (u - x) / tau would exceed it, then closes exponentially (exact)."""
    x, u, dt = np.asarray(x, dtype=float), np.asarray(u, dtype=float), np.asarray(dt, dtype=float)
    e = u - x
    sign = np.sign(e)
    band = accel * tau
    ramp = np.maximum((np.abs(e) - band) / accel, 0.0)  # [s] time spent on the rate limit
    ramping = dt <= ramp
    x_ramp = x + sign * accel * np.minimum(dt, ramp)
    x_edge = np.where(ramp > 0, u - sign * band, x)
    x_exp = u + (x_edge - u) * np.exp(-np.maximum(dt - ramp, 0.0) / tau)
    return np.where(ramping, x_ramp, x_exp)


def lag_response(
    commands: Commands, gain: float, tau: float, delay: float, q: Array, accel: float = math.inf
) -> Array:
    """The wheel speed [m/s] at times ``q`` [s] of a first-order lag ``tau`` [s], rate-limited to
    ``accel`` [m/s^2], driven by ``gain`` times the held setpoints ``delay`` [s] later; at rest
    before the first setpoint. Exact (solved over each hold), and smooth in ``delay`` and ``tau``."""
    t, u = commands.t, commands.u * gain
    dts = np.diff(t)
    x = np.empty(t.size)
    x[0] = 0.0
    xk = 0.0
    band = accel * tau
    for k in range(t.size - 1):  # the state at each setpoint change
        uk, dt = u[k], dts[k]
        e = uk - xk
        if abs(e) <= band:
            xk = uk + (xk - uk) * math.exp(-dt / tau)
        else:
            ramp = (abs(e) - band) / accel
            sign = 1.0 if e > 0 else -1.0
            if dt <= ramp:
                xk = xk + sign * accel * dt
            else:
                xk = uk - sign * band * math.exp(-(dt - ramp) / tau)
        x[k + 1] = xk
    s = q - delay
    hold = np.searchsorted(t, s, side="right") - 1
    before = hold < 0
    i = np.clip(hold, 0, t.size - 1)
    y = (
        _evolve(x[i], u[i], s - t[i], tau, accel)
        if math.isfinite(accel)
        else (u[i] + (x[i] - u[i]) * np.exp(-(s - t[i]) / tau))
    )
    y[before] = 0.0
    return y


def encoder_reading(
    commands: Commands,
    gain: float,
    tau: float,
    delay: float,
    q: Array,
    period: float,
    accel: float = math.inf,
) -> Array:
    """What the encoders report at arrival times ``q``: the mean wheel speed over the odometry
    ``period`` [s] before each (midpoint rule, 5 points)."""
    offsets = period * (np.arange(_AVERAGE_POINTS) + 0.5) / _AVERAGE_POINTS
    qs = np.concatenate([q - o for o in offsets])
    return lag_response(commands, gain, tau, delay, qs, accel).reshape(_AVERAGE_POINTS, q.size).mean(axis=0)


@dataclass(frozen=True)
class SideFit:
    """The identified drive of one side: gain, lag, delay (command log time -> odometry arrival)
    and the acceleration limit (unidentifiable when the drive never reached it)."""

    side: str
    fit: LeastSquaresFit

    @property
    def gain(self) -> Estimate:
        return self.fit["gain"]

    @property
    def time_constant(self) -> Estimate:
        return self.fit["time_constant"]

    @property
    def delay(self) -> Estimate:
        return self.fit["delay"]

    @property
    def max_accel(self) -> Estimate:
        return self.fit["max_accel"]

    def predict(self, commands: Commands, q: Array, period: float) -> Array:
        return encoder_reading(
            commands,
            self.gain.value,
            self.time_constant.value,
            self.delay.value,
            q,
            period,
            self.max_accel.value,
        )

    def speeds(self, commands: Commands, q: Array) -> Array:
        """The instantaneous wheel speed the model gives at host times ``q``."""
        return lag_response(
            commands, self.gain.value, self.time_constant.value, self.delay.value, q, self.max_accel.value
        )


def _steepest(t: Array, y: Array, span: float = 0.05) -> float:
    """The largest |dv/dt| [m/s^2] of the readings smoothed over ``span`` [s], a start for a_max."""
    n = max(int(round(span / float(np.median(np.diff(t))))), 1)
    if y.size <= 2 * n:
        return 3.0
    kernel = np.ones(n) / n
    ys, ts = np.convolve(y, kernel, mode="valid"), np.convolve(t, kernel, mode="valid")
    slope = np.abs(ys[n:] - ys[:-n]) / np.maximum(ts[n:] - ts[:-n], 1e-9)
    return float(min(max(np.max(slope) * 1.05, 0.3), 0.8 * ACCEL_CEILING))


#: [m/s^2] the fit's upper bound of the acceleration limit: a drive that never reaches it leaves it there
ACCEL_CEILING = 50.0


#: [m/s^2] acceleration limits the side fit's grid starts from (besides the steepest step and none)
ACCEL_LADDER = (0.5, 1.0, 2.0, 4.0)


def fit_side(side: str, commands: Commands, t: Array, y: Array, period: float) -> SideFit:
    """Fit (gain, tau, delay, max_accel) of one side to encoder readings ``y`` [m/s] arriving at ``t``."""
    if t.size < 20:
        raise IdentifyError(f"{side} wheel: only {t.size} odometry samples to fit")

    def residual(p: Array) -> Array:
        return encoder_reading(commands, p[0], p[1], p[2], t, period, p[3]) - y

    # the delay's cost has local minima a hold apart, and the cost is flat in an acceleration limit
    # the model never reaches: start from the best point of a coarse grid, the limit's candidates
    # being "none", the steepest measured acceleration (speeds averaged over 50 ms against
    # quantisation) and a ladder of 0.5-4 m/s^2. Not the steepest alone: one late frame after a
    # stall makes that step several times the real limit, and from there the optimiser settles in
    # a local minimum with a long lag standing in for the limit
    starts = [
        (1.0, tau0, d0, a0)
        for tau0 in (0.05, 0.15)
        for d0 in np.arange(0.0, 0.21, 0.02)
        for a0 in (*ACCEL_LADDER, _steepest(t, y), 0.8 * ACCEL_CEILING)
    ]
    best = min(starts, key=lambda p: float(np.sum(residual(np.array(p)) ** 2)))
    result = least_squares(
        residual,
        np.clip(np.array(best), [0.2, 0.002, -0.05, 0.2], [5.0, 2.0, 0.5, ACCEL_CEILING]),
        bounds=([0.2, 0.002, -0.05, 0.2], [5.0, 2.0, 0.5, ACCEL_CEILING]),
        x_scale=[0.1, 0.05, 0.01, 1.0],
        diff_step=1e-4,
    )
    fit = _intervals(
        ["gain", "time_constant", "delay", "max_accel"],
        ["-", "s", "s", "m/s^2"],
        result.x,
        result.jac,
        result.fun,
        absolute_floor={"delay": 0.01, "time_constant": 0.01},
    )
    if result.x[3] > 0.9 * ACCEL_CEILING:  # never on the limit: the data cannot say where it is
        fit = LeastSquaresFit(
            tuple(
                Estimate(e.name, e.value, math.inf, e.unit, False, "the drive never reached it")
                if e.name == "max_accel"
                else e
                for e in fit.estimates
            ),
            fit.residual_rms,
            fit.n,
            fit.rho,
        )
    return SideFit(side, fit)


#: [m/s] the deadbands the profile fit tries (Eq. (C5b)); a deadband that would swallow a cruise
#: setpoint is not a deadband
DEADBAND_GRID = tuple(round(0.0025 * i, 4) for i in range(41))
#: [m/s] below this half-width the deadband counts as determined even when it is ~0
DEADBAND_FLOOR = 0.005


def apply_deadband(commands: Commands, deadband: float) -> Commands:
    """Eq. (C5b)'s deadband on held setpoints: |u| < deadband gives 0."""
    return Commands(commands.t, np.where(np.abs(commands.u) < deadband, 0.0, commands.u))


def fit_deadband(
    sides: dict[str, SideFit], commands: dict[str, Commands], t: Array, y: dict[str, Array], period: float
) -> Estimate:
    """The chassis' deadband [m/s] by profile: the sides' squared residual over ``DEADBAND_GRID``
    with their other parameters held at the fit; the 95 % interval is where
    n_eff ln(RSS / RSS_min) <= 3.84 (n_eff = n (1 - rho) / (1 + rho), rho the residuals' lag-1
    autocorrelation). Unidentifiable when that interval reaches the grid's end, is wider than the
    value, or reaches 0 beyond the floor ``DEADBAND_FLOOR``: only setpoints near 0 (starts, stops, a
    spin's zero crossings) see it, and a drive that passes through them once or twice does not
    determine it."""
    rss = []
    for db in DEADBAND_GRID:
        total = 0.0
        for name, side in sides.items():
            pred = side.predict(apply_deadband(commands[name], db), t, period)
            total += float(np.sum((pred - y[name]) ** 2))
        rss.append(total)
    r = np.array(rss)
    best = int(np.argmin(r))
    rho = max(min(sides["left"].fit.rho, sides["right"].fit.rho), 0.0)
    n_eff = 2 * t.size * (1.0 - rho) / (1.0 + rho)
    inside = np.nonzero(n_eff * np.log(np.maximum(r, 1e-300) / max(r[best], 1e-300)) <= 3.84)[0]
    lo, hi = DEADBAND_GRID[int(inside[0])], DEADBAND_GRID[int(inside[-1])]
    # the middle of the interval: setpoints at a few levels leave the residual flat between them
    value = 0.5 * (lo + hi)
    half = 0.5 * (hi - lo) + (DEADBAND_GRID[1] - DEADBAND_GRID[0])  # the edges lie between grid points
    if int(inside[-1]) == len(DEADBAND_GRID) - 1:
        return Estimate("deadband", value, math.inf, "m/s", False, f"the residual is flat up to {hi:g} m/s")
    if (lo == 0.0 and hi > DEADBAND_FLOOR) or half > max(value, DEADBAND_FLOOR):
        why = f"95 % interval [{lo:g}, {hi:g}] m/s: from none to a deadband wider than the floor"
        return Estimate("deadband", value, half, "m/s", False, why)
    return Estimate("deadband", value, half, "m/s")


# ---- the yaw rate: gyro against the wheels ----------------------------------------------------------


def linear_fit(
    names: list[str], units: list[str], a: Array, b: Array, absolute_floor: dict[str, float] | None = None
) -> LeastSquaresFit:
    """b ~ a x by scipy's least_squares (linear), with the intervals of :func:`_intervals`."""
    if a.shape[0] <= a.shape[1]:
        raise IdentifyError(f"{', '.join(names)}: {a.shape[0]} equations for {a.shape[1]} unknowns")
    result = least_squares(lambda x: a @ x - b, np.zeros(a.shape[1]), method="lm")
    return _intervals(names, units, result.x, a, result.fun, absolute_floor=absolute_floor)


def fit_gyro(wheel_yaw_rate: Array, gyro: Array) -> LeastSquaresFit:
    """gyro = k (v_r - v_l) / L + b: k = s_g (1 - turn_slip) / chi [-], b the bias [rad/s]."""
    a = np.column_stack([wheel_yaw_rate, np.ones_like(wheel_yaw_rate)])
    return linear_fit(["gyro_per_wheel_rate", "gyro_bias"], ["-", "rad/s"], a, gyro, {"gyro_bias": 0.01})


def fit_heading(wheel_turn: Array, heading_change: Array) -> LeastSquaresFit:
    """GNSS heading change = c x wheel turn (v_r - v_l) / L integrated: c = (1 - turn_slip) / chi."""
    return linear_fit(["heading_per_wheel_turn"], ["-"], wheel_turn[:, None], heading_change)


def fit_lateral(lateral_basis: Array, residual_motion: Array) -> LeastSquaresFit:
    """GNSS displacement less the forward motion = x_ICR B_icr + k_s B_slip (both axes stacked)."""
    return linear_fit(
        ["icr_offset", "lateral_slip"],
        ["m", "s"],
        lateral_basis,
        residual_motion,
        {"icr_offset": 0.05, "lateral_slip": 0.02},
    )


# ---- the round trip of the command counter ---------------------------------------------------------


@dataclass(frozen=True)
class RoundTrip:
    """From each Status's ``last_command_counter`` back to the drive command that carried it: the
    round trip r = t(Status arrival) - t(command sent) lies in [L, L + P + jitter) for L the forward
    plus the return delay and P the command period (the next command had not been applied when the
    Status left). So L <= min r, and without jitter L >= min r - P. ``minimum`` is the 5th
    percentile of r, not its minimum: after a stall longer than 16 commands the 4-bit counter
    aliases and a few echoes match a later command."""

    samples: int
    minimum: float  # [s] 5th percentile of the round trips
    median: float  # [s]
    period: float  # [s]

    @property
    def low(self) -> float:
        return max(self.minimum - self.period, 0.0)

    @property
    def high(self) -> float:
        return self.minimum


def _echoed(
    sent_t: Array, sent_counter: NDArray[np.int64], ts: float, counter: int, horizon: float
) -> int | None:
    """The index of the latest command with ``counter`` sent before ``ts`` [s] and less than
    ``horizon`` [s] before it; None if there is none."""
    k = int(np.searchsorted(sent_t, ts, side="left")) - 1
    while k >= 0 and ts - sent_t[k] < horizon:
        if sent_counter[k] == counter:
            return k
        k -= 1
    return None


def round_trip(
    sent_t: Array,
    sent_counter: NDArray[np.int64],
    status_t: Array,
    status_counter: NDArray[np.int64],
    modulus: int,
) -> RoundTrip | None:
    """Match each Status counter to the latest command with that counter sent before it."""
    if sent_t.size < 2 or status_t.size == 0:
        return None
    period = float(np.median(np.diff(sent_t)))
    horizon = 0.8 * modulus * period  # beyond it the rolling counter is ambiguous
    trips = []
    for ts, c in zip(status_t, status_counter):
        k = _echoed(sent_t, sent_counter, float(ts), int(c), horizon)
        if k is not None:
            trips.append(ts - sent_t[k])
    if not trips:
        return None
    arr = np.asarray(trips)
    return RoundTrip(len(trips), float(np.percentile(arr, 5)), float(np.median(arr)), period)


@dataclass(frozen=True)
class AgeRoundTrip:
    """The command round trip with the chassis' hold time taken out (docs/CONTROL_LAW.md section 18
    Eq. D19): RT_j = t_a,j - t_{n_j} - a_j, both ways of the link plus the chassis' wait before it
    took the frame in, to the age's 0.5 ms rounding. Samples whose age the echo cannot have (more
    than the next command's send spacing plus one command period + 0.5 ms: the host's bracket check,
    :func:`~orchard_hil.run.roundtrip.age_in_bracket`) are dropped and counted.
    ``low``/``high``: the order-statistic 95 % interval of the median (distribution-free)."""

    samples: int
    dropped: int
    median: float  # [s]
    low: float  # [s]
    high: float  # [s]
    coverage: float  # [1] exact coverage of [low, high]


def age_round_trip(
    sent_t: Array,
    sent_counter: NDArray[np.int64],
    status_t: Array,
    status_counter: NDArray[np.int64],
    status_age: Array,
    modulus: int,
) -> AgeRoundTrip | None:
    """Eq. (D19) on every Status with a known age (NaN: not known), matched to the latest command
    with its counter sent before it, as :func:`round_trip` does; None without a known age."""
    from orchard_hil.twin.statistics import median_interval

    known = np.isfinite(status_age)
    if sent_t.size < 2 or not np.any(known):
        return None
    period = float(np.median(np.diff(sent_t)))
    horizon = 0.8 * modulus * period
    trips: list[float] = []
    dropped = 0
    for ts, c, age in zip(status_t[known], status_counter[known], status_age[known]):
        k = _echoed(sent_t, sent_counter, float(ts), int(c), horizon)
        if k is None:
            continue
        spacing = float(sent_t[k + 1] - sent_t[k]) if k + 1 < sent_t.size else math.inf
        if age_in_bracket(float(age), spacing, period):
            trips.append(age_sample(float(ts), float(sent_t[k]), float(age)))
        else:
            dropped += 1
    if not trips:
        return None
    iv = median_interval(trips, 0.95)
    return AgeRoundTrip(len(trips), dropped, iv.median, iv.lo, iv.hi, iv.coverage)


# ---- validation ------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Validation:
    """Free-run prediction on data the fit did not see: RMS error and variance accounted for."""

    name: str
    unit: str
    rms: float
    vaf: float  # [%] 100 (1 - var(error) / var(measured))
    n: int


def validate(name: str, unit: str, measured: Array, predicted: Array) -> Validation:
    err = measured - predicted
    var = float(np.var(measured))
    vaf = 100.0 * (1.0 - float(np.var(err)) / var) if var > 0 else math.nan
    return Validation(name, unit, float(np.sqrt(np.mean(err**2))), vaf, int(measured.size))


@dataclass
class Identification:
    """Everything identified from one session, for the report and the chassis file."""

    sides: dict[str, SideFit]
    gyro: LeastSquaresFit | None
    heading: LeastSquaresFit | None
    lateral: LeastSquaresFit | None
    round_trip: RoundTrip | None
    validation: list[Validation]
    estimates: list[Estimate]
    notes: list[str] = field(default_factory=list)
    fit_window: tuple[float, float] = (0.0, 0.0)
    validation_window: tuple[float, float] = (0.0, 0.0)
    traces: dict[str, Array] = field(default_factory=dict)  # measured and predicted, for --plot
    age_round_trip: AgeRoundTrip | None = None  # Eq. (D19), where the Status carries the age

    def estimate(self, name: str) -> Estimate:
        for e in self.estimates:
            if e.name == name:
                return e
        raise KeyError(name)


def ratio(num: Estimate, den: Estimate, name: str, unit: str) -> Estimate:
    """num / den with first-order propagated interval (independent errors)."""
    value = num.value / den.value
    half = abs(value) * math.hypot(num.half_width / num.value, den.half_width / den.value)
    ok = num.identifiable and den.identifiable and math.isfinite(half)
    return Estimate(name, value, half, unit, ok, "" if ok else f"needs {num.name} and {den.name}")


def combine(a: Estimate, b: Estimate, name: str) -> Estimate:
    """The inverse-variance mean of two estimates of one quantity."""
    if not (a.identifiable and b.identifiable):
        good = a if a.identifiable else b
        return Estimate(name, good.value, good.half_width, good.unit, good.identifiable, good.why)
    wa, wb = 1.0 / a.half_width**2, 1.0 / b.half_width**2
    value = (wa * a.value + wb * b.value) / (wa + wb)
    return Estimate(name, value, 1.0 / math.sqrt(wa + wb), a.unit)


__all__ = [
    "AgeRoundTrip",
    "Callable",
    "Commands",
    "Estimate",
    "Identification",
    "IdentifyError",
    "LeastSquaresFit",
    "RoundTrip",
    "SideFit",
    "Validation",
    "age_round_trip",
    "combine",
    "encoder_reading",
    "fit_gyro",
    "fit_heading",
    "fit_lateral",
    "fit_side",
    "lag_response",
    "linear_fit",
    "ratio",
    "round_trip",
    "validate",
]

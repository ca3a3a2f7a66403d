"""One identification: the fits of :mod:`orchard_hil.identify.fit` in order, on a session's arrays.

Pure: :class:`SessionData` in, :class:`Identification` out. The first ``FIT_FRACTION`` of the driven
time is fitted, the rest validates the free-run prediction.
"""

from __future__ import annotations

import math

import numpy as np

from orchard_hil.identify.fit import (
    Array,
    Commands,
    Estimate,
    Identification,
    IdentifyError,
    LeastSquaresFit,
    SideFit,
    age_round_trip,
    combine,
    fit_deadband,
    fit_gyro,
    fit_heading,
    fit_side,
    linear_fit,
    ratio,
    round_trip,
    validate,
)
from orchard_hil.identify.session import COUNTER_MODULUS, SessionData
from orchard_hil.identify.telemetry import telemetry_latency

FIT_FRACTION = 0.7


def tick_times(cmd_t: Array, sent_t: Array) -> Array:
    """Each drive frame's tick time t_n (the /control/command record of the tick that sent it, at
    most one command period before the frame's write): Eq. (D19) runs from the tick, so the host's
    compute before it writes is in the round trip as it is in the fitted latency. A frame without
    such a record keeps its own write time."""
    if cmd_t.size == 0 or sent_t.size < 2:
        return sent_t
    period = float(np.median(np.diff(sent_t)))
    k = np.searchsorted(cmd_t, sent_t + 1e-9, side="right") - 1
    tick = cmd_t[np.clip(k, 0, None)]
    ok = (k >= 0) & (sent_t - tick < period)
    return np.where(ok, tick, sent_t)


#: [s] spacing of the GNSS windows of the heading and lateral fits
WINDOW = 2.0
#: [s] length of the chunks of the lateral fit (each with its own anchor)
CHUNK = 4.0
#: [rad/s] rms yaw rate below which the fit window has no turns (the turn parameters not excited)
MIN_TURNING = 0.1
#: |correlation| of two estimates beyond which the data cannot tell them apart
CONFOUNDED = 0.95
#: [s] integration grid of the wheel model inside a GNSS window
GRID = 0.002


def _driven_window(data: SessionData) -> tuple[float, float]:
    """From the first command to the last odometry sample while the chassis was enabled."""
    start = float(data.cmd_t[0])
    end = float(data.odo_t[-1])
    if data.status_t.size and data.status_enabled.any():
        enabled_t = data.status_t[data.status_enabled]
        start = max(start, float(enabled_t[0]) - 0.2)  # Status is 10 Hz: enabled up to 0.1 s earlier
        end = min(end, float(enabled_t[-1]))
    if end - start < 5.0:
        raise IdentifyError(f"only {max(end - start, 0.0):.1f} s of driving in the log: at least 5 s needed")
    return start, end


class WheelModel:
    """The fitted sides as instantaneous true wheel speeds on the host's clock (telemetry delay
    counted in each side's delay: this is what the host sees of the odometry and the gyro). The
    GNSS receiver has its own link: against it the wheels are read ``telemetry`` [s] later (their
    speed at t reached the host at t + telemetry), :meth:`at_receiver`."""

    def __init__(
        self,
        sides: dict[str, SideFit],
        left: Commands,
        right: Commands,
        track: float,
        telemetry: float = 0.0,
        offset: float = 0.0,
    ) -> None:
        self.sides, self.left, self.right, self.track = sides, left, right, track
        self.telemetry = telemetry  # [s]
        self.offset = offset  # [s] the wheels are read this much later than asked

    def speeds(self, q: Array) -> tuple[Array, Array]:
        q = q + self.offset
        return self.sides["left"].speeds(self.left, q), self.sides["right"].speeds(self.right, q)

    def yaw_rate(self, q: Array) -> Array:
        vl, vr = self.speeds(q)
        return (vr - vl) / self.track

    def at_receiver(self) -> WheelModel:
        """The same model on the receiver's clock (read ``telemetry`` later)."""
        return WheelModel(self.sides, self.left, self.right, self.track, self.telemetry, self.telemetry)


def identify(data: SessionData) -> Identification:
    """Fit the chassis model to one session's arrays."""
    start, end = _driven_window(data)
    split = start + FIT_FRACTION * (end - start)
    notes = list(data.notes)
    if data.truncated:
        notes.append(f"the log is truncated: identified from the {end - start:.1f} s up to the cut")
    L = data.track_width
    keep = data.cmd_t <= end
    cmd_t, v, w = data.cmd_t[keep], data.cmd_v[keep], data.cmd_w[keep]
    u_left, u_right = v - 0.5 * w * L, v + 0.5 * w * L
    period = float(np.median(np.diff(data.odo_t)))
    in_fit = (data.odo_t >= start) & (data.odo_t <= split)
    in_val = (data.odo_t > split) & (data.odo_t <= end)
    measured = {"left": data.v_left, "right": data.v_right}

    def fit_sides(ul: Array, ur: Array) -> tuple[dict[str, SideFit], dict[str, Commands], float]:
        commands = {"left": Commands(cmd_t, ul), "right": Commands(cmd_t, ur)}
        fits = {
            name: fit_side(name, commands[name], data.odo_t[in_fit], measured[name][in_fit], period)
            for name in ("left", "right")
        }
        return fits, commands, sum(f.fit.residual_rms**2 for f in fits.values())

    sides, commands, cost = fit_sides(u_left, u_right)
    limit = _wheel_speed_limit(
        data, u_left, u_right, gains=(sides["left"].gain.value, sides["right"].gain.value)
    )
    if limit is not None:
        # the wheels never reached what was asked: a limit, or only the lag? The data decide (a
        # likelihood ratio test: the limited model has one parameter more). The limit is in setpoint
        # units (the measured top over its side's gain); the measured top itself lies below it (the
        # lag approaches it, the encoders average it), so it is profiled with the sides held
        peak = np.maximum(np.maximum(np.abs(u_left), np.abs(u_right)), 1e-12)
        t_fit = data.odo_t[in_fit]

        def scaled(value: float) -> tuple[Array, Array]:
            k = np.minimum(1.0, value / peak)
            return u_left * k, u_right * k

        def rss(value: float, fits: dict[str, SideFit]) -> float:
            ul, ur = scaled(value)
            return sum(
                float(np.sum((fits[n].predict(Commands(cmd_t, u), t_fit, period) - measured[n][in_fit]) ** 2))
                for n, u in (("left", ul), ("right", ur))
            )

        limited = fit_sides(*scaled(limit.value))
        grid = limit.value * (LIMIT_PROFILE[0] + LIMIT_PROFILE[1] * np.arange(LIMIT_PROFILE[2]))
        profile = np.array([rss(float(v), limited[0]) for v in grid])
        best = float(grid[int(np.argmin(profile))])
        if abs(best - limit.value) > LIMIT_PROFILE[1] * limit.value:
            limited = fit_sides(*scaled(best))
        rho = max(min(sides["left"].fit.rho, sides["right"].fit.rho), 0.0)
        n_eff = 2 * t_fit.size * (1.0 - rho) / (1.0 + rho)
        inside = grid[n_eff * np.log(profile / max(float(np.min(profile)), 1e-300)) <= CHI2_95_1]
        # the profile's edges lie between grid points: one step more on each side
        half = max(best - float(inside.min()), float(inside.max()) - best) + LIMIT_PROFILE[1] * limit.value
        limit = Estimate("max_wheel_speed", best, half, "m/s", True, "")
        lr = n_eff * math.log(cost / limited[2]) if limited[2] > 0 else math.inf
        if lr > CHI2_95_1:
            sides, commands, cost = limited
            notes.append(
                f"commands asked for wheel speeds above a {limit.value:.3g} m/s limit (the wheels' highest "
                "speed over their gain, profiled): scaled as the firmware does (keeping the turning "
                f"radius); the fit's residual fell to {math.sqrt(limited[2] / 2):.3g} m/s rms "
                f"(likelihood ratio {lr:.1f} > {CHI2_95_1})"
            )
        else:
            limit = None
    left, right = commands["left"], commands["right"]
    traces: dict[str, Array] = {"odo_t": data.odo_t, "imu_t": data.imu_t, "gyro": data.yaw_rate}
    validation = []
    for name in ("left", "right"):
        predicted = sides[name].predict(commands[name], data.odo_t, period)
        y = measured[name]
        validation.append(validate(f"v_{name}", "m/s", y[in_val], predicted[in_val]))
        traces[f"v_{name}"], traces[f"v_{name}_model"] = y, predicted
    estimates: list[Estimate] = []
    for name in ("left", "right"):
        side = sides[name]
        for e in side.fit.estimates:
            estimates.append(
                Estimate(f"{name}.{e.name}", e.value, e.half_width, e.unit, e.identifiable, e.why)
            )
    if limit is not None:
        estimates.append(limit)
    lag = combine(sides["left"].time_constant, sides["right"].time_constant, "motor_time_constant")
    delay = combine(sides["left"].delay, sides["right"].delay, "latency")
    if data.course_t.size:
        telemetry = telemetry_latency(
            data.course_t, data.course_speed, data.odo_t, data.v_left, data.v_right, window=(start, end)
        )
    else:
        telemetry = Estimate(
            "telemetry_latency", math.nan, math.nan, "s", False, "no speed over ground (RMC) in the log"
        )
    deadband = fit_deadband(
        sides,
        commands,
        data.odo_t[in_fit],
        {name: measured[name][in_fit] for name in ("left", "right")},
        period,
    )
    estimates += [lag, delay, telemetry, deadband]
    shift = max(telemetry.value, 0.0) if telemetry.identifiable else 0.0
    wheels = WheelModel(sides, left, right, L, telemetry=shift)

    # the gyro against the wheels: k = s_g / chi and the bias
    imu_fit = (data.imu_t >= start) & (data.imu_t <= split)
    imu_val = (data.imu_t > split) & (data.imu_t <= end)
    wheel_rate = wheels.yaw_rate(data.imu_t)
    gyro = fit_gyro(wheel_rate[imu_fit], data.yaw_rate[imu_fit])
    k, bias = gyro["gyro_per_wheel_rate"], gyro["gyro_bias"]
    gyro_model = k.value * wheel_rate + bias.value
    traces["gyro_model"] = gyro_model
    validation.append(validate("yaw_rate", "rad/s", data.yaw_rate[imu_val], gyro_model[imu_val]))
    estimates.append(Estimate("gyro_bias", bias.value, bias.half_width, "rad/s", bias.identifiable, bias.why))

    turning = float(np.sqrt(np.mean(wheel_rate[imu_fit] ** 2))) if imu_fit.any() else 0.0
    heading = lateral = None
    if turning < MIN_TURNING:
        # only the controller's corrections turn the robot: the tight intervals such a fit gives
        # rest on the model being exact at a few hundredths of a rad/s, which no real chassis is
        why = f"no turns: yaw rate {turning:.3g} rad/s rms in the fit, under {MIN_TURNING:g}"
        for name, unit in (
            ("track_width_factor", "-"),
            ("gyro_scale", "-"),
            ("icr_offset", "m"),
            ("lateral_slip", "s"),
        ):
            estimates.append(Estimate(name, math.nan, math.inf, unit, False, why))
    else:
        heading = _heading_fit(data, wheels.at_receiver(), start, split)
        one = Estimate("one", 1.0, 0.0, "-")
        if heading is not None:
            c = heading["heading_per_wheel_turn"]
            chi = (
                ratio(one, c, "track_width_factor", "-")
                if c.identifiable
                else _unidentified(c, "track_width_factor")
            )
            gyro_scale = ratio(k, c, "gyro_scale", "-") if c.identifiable else _unidentified(c, "gyro_scale")
            true_rate = c.value
        else:
            chi = (
                ratio(one, k, "track_width_factor", "-")
                if k.identifiable
                else _unidentified(k, "track_width_factor")
            )
            why = (
                "no GNSS heading: confounded with chi"
                if data.heading_t.size < 10
                else f"fewer than 3 GNSS heading windows of {WINDOW:g} s in the fit: confounded with chi"
            )
            gyro_scale = Estimate("gyro_scale", 1.0, math.inf, "-", False, why)
            notes.append(f"track_width_factor from the gyro with gyro scale 1 assumed ({why})")
            true_rate = k.value
        estimates += [chi, gyro_scale]
        lateral = _lateral_fit(data, wheels.at_receiver(), true_rate, start, split)
        if lateral is not None:
            estimates += list(lateral.estimates)
        else:
            for name, unit in (("icr_offset", "m"), ("lateral_slip", "s")):
                why = "too few RTK-fixed GNSS positions and headings in the fit"
                estimates.append(Estimate(name, 0.0, math.inf, unit, False, why))

    trip = None
    if data.sent_t.size and data.status_t.size:
        enabled = data.status_enabled & (data.status_t >= start) & (data.status_t <= end)
        trip = round_trip(
            data.sent_t,
            data.sent_counter,
            data.status_t[enabled],
            data.status_counter[enabled],
            COUNTER_MODULUS,
        )
    age_trip = None
    if data.sent_t.size and data.status_age.size:
        enabled = data.status_enabled & (data.status_t >= start) & (data.status_t <= end)
        age_trip = age_round_trip(
            tick_times(data.cmd_t, data.sent_t),
            data.sent_counter,
            data.status_t[enabled],
            data.status_counter[enabled],
            data.status_age[enabled],
            COUNTER_MODULUS,
        )
    return Identification(
        age_round_trip=age_trip,
        sides=sides,
        gyro=gyro,
        heading=heading,
        lateral=lateral,
        round_trip=trip,
        validation=validation,
        estimates=estimates,
        notes=notes,
        fit_window=(start, split),
        validation_window=(split, end),
        traces=traces,
    )


#: a wheel speed limit is taken when the likelihood ratio n_eff ln(RSS / RSS_limited) of the side fits
#: exceeds the chi^2(1) 95 % point (the limit is one parameter more)
CHI2_95_1 = 3.84
#: the limit's profile: (first factor, step, count) of the measured top over its side's gain
LIMIT_PROFILE = (0.98, 0.0025, 33)
#: a command this much above the highest wheel speed measured counts as beyond the chassis's limit
_OVER = 1.03


def _wheel_speed_limit(
    data: SessionData, u_left: Array, u_right: Array, gains: tuple[float, float] = (1.0, 1.0)
) -> Estimate | None:
    """The chassis's wheel speed limit when the commands asked for more than the wheels ever did, in
    setpoint units (the firmware's ``max_wheel_speed``, which scales both setpoints before each
    side's gain, Eq. (C5b)): each side's highest measured speed (5-sample mean, against encoder
    quantisation) over that side's ``gains``, the larger of the two; its interval the spread of
    those means near the top. None when the commands stayed within reach.

    Over the gain, not the measured top itself: on a real-time heavy-preset log (left gain 0.97,
    limit 1.4 m/s, the outer wheel of the headland turn at the limit for 0.3 s) the top 1.348 m/s
    as the limit left the limited fit no better than the unlimited one (ratio 1.006), which then
    stood a 0.136 s lag and a 38 ms delay in for the limit on that side (truth 0.12 s, 43 ms)."""
    if data.v_left.size < 10:
        return None
    tops, spreads = [], []
    for v, g in ((data.v_left, gains[0]), (data.v_right, gains[1])):
        smooth = np.convolve(np.abs(v), np.ones(5) / 5, mode="valid")
        top = float(np.max(smooth))
        near = smooth[smooth >= 0.98 * top]
        scale = g if math.isfinite(g) and g > 0 else 1.0
        tops.append(top / scale)
        spreads.append(float(np.ptp(near)) / scale)
    side = int(np.argmax(tops))
    top = tops[side]
    asked = np.maximum(np.abs(u_left), np.abs(u_right))
    if top <= 0 or float(np.mean(asked > _OVER * top)) < 0.01:
        return None
    half = max(spreads[side], 0.005)
    return Estimate("max_wheel_speed", top, half, "m/s", True, "")


def _unidentified(source: Estimate, name: str) -> Estimate:
    return Estimate(name, math.nan, math.inf, "-", False, source.why or f"{source.name} not identified")


def _windows(t: Array, start: float, end: float) -> list[tuple[int, int]]:
    """Index pairs (a, b) of samples ~WINDOW apart inside [start, end], not overlapping."""
    idx = np.flatnonzero((t >= start) & (t <= end))
    pairs = []
    i = 0
    while i < idx.size:
        a = idx[i]
        j = int(np.searchsorted(t, t[a] + WINDOW - 1e-6))
        if j >= t.size or t[j] > end:
            break
        pairs.append((int(a), j))
        i = int(np.searchsorted(idx, j))
    return pairs


def _heading_fit(data: SessionData, wheels: WheelModel, start: float, end: float) -> LeastSquaresFit | None:
    """The GNSS heading change over each window against the wheels' turn (Eq. (C1))."""
    if data.heading_t.size < 10:
        return None
    pairs = _windows(data.heading_t, start, end)
    if len(pairs) < 3:
        return None
    turns, changes = [], []
    for a, b in pairs:
        ta, tb = data.heading_t[a], data.heading_t[b]
        q = np.linspace(ta, tb, max(int((tb - ta) / GRID), 2) + 1)
        turns.append(float(np.trapezoid(wheels.yaw_rate(q), q)))
        changes.append(float(data.heading[b] - data.heading[a]))
    return fit_heading(np.array(turns), np.array(changes))


def _lateral_fit(
    data: SessionData, wheels: WheelModel, rate_per_wheel: float, start: float, end: float
) -> LeastSquaresFit | None:
    """Every RTK-fixed GNSS position against the wheels' dead reckoning, in chunks of CHUNK seconds
    each with its own free anchor (so heading and speed errors cannot accumulate beyond a chunk):
    p_j - F(t_j) = a_chunk + x_ICR B_icr(t_j) + k B_slip(t_j), Eq. (C2)-(C4), with F the forward
    motion and B the motion a unit lateral term would add, integrated along the heading from the
    GNSS heading (the chunk's mean offset to the integrated wheel turn) and the wheels' turn."""
    if data.gnss_t.size < 10 or data.heading_t.size < 10:
        return None
    edges = np.arange(start, end - 0.5 * CHUNK, CHUNK)
    blocks: list[tuple[Array, Array, Array, Array]] = []  # per chunk: (rhs x/y, B_icr, B_slip) at epochs
    for ta in edges:
        tb = min(ta + CHUNK, end)
        sel = np.flatnonzero((data.gnss_t >= ta) & (data.gnss_t <= tb))
        hsel = np.flatnonzero((data.heading_t >= ta) & (data.heading_t <= tb))
        if sel.size < 5 or hsel.size < 5:
            continue
        q = np.linspace(ta, tb, max(int((tb - ta) / GRID), 2) + 1)
        vl, vr = wheels.speeds(q)
        vx = 0.5 * (vl + vr)
        w = rate_per_wheel * (vr - vl) / wheels.track
        turned = _cumulative(w, q)
        theta0 = float(np.mean(data.heading[hsel] - np.interp(data.heading_t[hsel], q, turned)))
        theta = theta0 + turned
        c, s = np.cos(theta), np.sin(theta)
        # a lateral velocity v_y moves the body by R(theta) (0, v_y) = (-v_y sin, v_y cos)
        fx, fy = _cumulative(vx * c, q), _cumulative(vx * s, q)
        ix, iy = _cumulative(w * s, q), _cumulative(-w * c, q)  # v_y = -x_icr w
        sx, sy = _cumulative(vx * w * s, q), _cumulative(-vx * w * c, q)  # v_y = -k v w
        te = data.gnss_t[sel]
        rhs = np.concatenate(
            [data.gnss_x[sel] - np.interp(te, q, fx), data.gnss_y[sel] - np.interp(te, q, fy)]
        )
        b_icr = np.concatenate([np.interp(te, q, ix), np.interp(te, q, iy)])
        b_slip = np.concatenate([np.interp(te, q, sx), np.interp(te, q, sy)])
        blocks.append((rhs, b_icr, b_slip, np.repeat([0, 1], sel.size)))
    if len(blocks) < 2:
        return None
    n_rows = sum(b[0].size for b in blocks)
    n_anchor = 2 * len(blocks)
    a_mat = np.zeros((n_rows, 2 + n_anchor))
    b_vec = np.empty(n_rows)
    row = 0
    for i, (rhs, b_icr, b_slip, axis) in enumerate(blocks):
        n = rhs.size
        a_mat[row : row + n, 0] = b_icr
        a_mat[row : row + n, 1] = b_slip
        a_mat[row + np.flatnonzero(axis == 0), 2 + 2 * i] = 1.0
        a_mat[row + np.flatnonzero(axis == 1), 3 + 2 * i] = 1.0
        b_vec[row : row + n] = rhs
        row += n
    anchors = [f"anchor{i}" for i in range(n_anchor)]
    floors = {"icr_offset": 0.05, "lateral_slip": 0.02}
    both = linear_fit(
        ["icr_offset", "lateral_slip", *anchors], ["m", "s"] + ["m"] * n_anchor, a_mat, b_vec, floors
    )
    icr, slip = both["icr_offset"], both["lateral_slip"]
    corr = abs(float(both.correlation[0, 1])) if both.correlation is not None else 1.0
    if icr.identifiable and slip.identifiable and corr < CONFOUNDED:
        return LeastSquaresFit((icr, slip), both.residual_rms, both.n, both.rho)
    # turns all at one speed: x_ICR and the skid act alike (v_y = -(x_ICR + k v) w); fit x_ICR alone
    keep = [0, *range(2, 2 + n_anchor)]
    alone = linear_fit(["icr_offset", *anchors], ["m"] * (1 + n_anchor), a_mat[:, keep], b_vec, floors)
    slip = Estimate(
        "lateral_slip",
        0.0,
        math.inf,
        "s",
        False,
        "turns at one speed: confounded with the ICR offset (x_ICR is the effective x_ICR + k v)",
    )
    return LeastSquaresFit((alone["icr_offset"], slip), alone.residual_rms, alone.n, alone.rho)


def _cumulative(f: Array, q: Array) -> Array:
    """The running trapezoidal integral of ``f`` over the grid ``q`` (0 at q[0])."""
    return np.concatenate([[0.0], np.cumsum(0.5 * (f[1:] + f[:-1]) * np.diff(q))])

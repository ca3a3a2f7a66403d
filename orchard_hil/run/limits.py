"""Host-side velocity and acceleration limits for (v, w), preserving curvature where possible.

The control law (docs/CONTROL_LAW.md section 7) applies no limits; a deployed robot does, in a separate
stage after the law (and the chassis applies its own again). Scaling v and w by one common factor keeps
the commanded curvature kappa = w / v, so the robot slows down along the arc it was asked to drive
instead of cutting the corner, which clamping each axis on its own would do.

Pure: numbers in, numbers out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from protocols.configfile import ConfigError, non_negative, positive


@dataclass(frozen=True)
class LimitsConfig:
    """The ``[limits]`` table: host-side command limits."""

    v_max: float = positive("m/s", 1.5, "largest |v| sent to the chassis")
    w_max: float = positive("rad/s", 2.0, "largest |w| sent to the chassis")
    a_max: float = positive("m/s^2", 2.0, "largest |dv/dt|")
    alpha_max: float = positive("rad/s^2", 6.0, "largest |dw/dt|")
    wheel_speed_max: float = non_negative(
        "m/s", 0.0, "largest |v| + |w| L/2 of either side (0: no wheel limit)"
    )
    track_width: float = positive("m", 0.6, "L of docs/CONTROL_LAW.md Eq. (1), for the wheel limit")

    def __post_init__(self) -> None:
        for name in ("v_max", "w_max", "a_max", "alpha_max"):
            if not math.isfinite(getattr(self, name)):
                raise ConfigError(f"limits.{name}: must be finite")


@dataclass(slots=True)  # not frozen: a frozen __init__ costs ~8x in the tick
class LimitedCommand:
    """The command after limits, and which limits acted."""

    v: float
    w: float
    velocity_limited: bool
    accel_limited: bool
    curvature_kept: bool


def _scale_interval(target: float, previous: float, step: float) -> tuple[float, float]:
    """The k for which |k * target - previous| <= step, as an interval (may be empty: lo > hi)."""
    if target == 0.0:
        return (-math.inf, math.inf) if abs(previous) <= step else (math.inf, -math.inf)
    a = (previous - step) / target
    b = (previous + step) / target
    return (min(a, b), max(a, b))


def limit_command(
    v: float, w: float, v_prev: float, w_prev: float, dt: float, cfg: LimitsConfig
) -> LimitedCommand:
    """Apply velocity then acceleration limits to the requested (v, w).

    1. Velocity: scale (v, w) by k = min(1, v_max/|v|, w_max/|w|, wheel_speed_max/(|v| + |w| L/2))
       (curvature kept; the last term keeps both sides' wheel speeds, Eq. (1), within the motors' limit).
    2. Acceleration over ``dt`` [s] from the previous command: find the largest common factor
       k in [0, 1] with |k v - v_prev| <= a_max dt and |k w - w_prev| <= alpha_max dt. If none exists
       (the requested curvature differs too much from the current motion) each axis is rate-limited on
       its own and ``curvature_kept`` is False.
    Non-finite inputs are the caller's error (the supervisor zeroes them before this stage).
    """
    k_vel = 1.0
    if abs(v) > cfg.v_max:
        k_vel = min(k_vel, cfg.v_max / abs(v))
    if abs(w) > cfg.w_max:
        k_vel = min(k_vel, cfg.w_max / abs(w))
    if cfg.wheel_speed_max > 0.0:
        wheel = abs(v) + abs(w) * 0.5 * cfg.track_width
        if wheel > cfg.wheel_speed_max:
            k_vel = min(k_vel, cfg.wheel_speed_max / wheel)
    v1, w1 = v * k_vel, w * k_vel
    velocity_limited = k_vel < 1.0

    dv_max = cfg.a_max * max(dt, 0.0)
    dw_max = cfg.alpha_max * max(dt, 0.0)
    if abs(v1 - v_prev) <= dv_max and abs(w1 - w_prev) <= dw_max:
        return LimitedCommand(v1, w1, velocity_limited, False, True)

    lo_v, hi_v = _scale_interval(v1, v_prev, dv_max)
    lo_w, hi_w = _scale_interval(w1, w_prev, dw_max)
    lo, hi = max(lo_v, lo_w, 0.0), min(hi_v, hi_w, 1.0)
    if lo <= hi and (v1 != 0.0 or w1 != 0.0):
        k = hi
        return LimitedCommand(v1 * k, w1 * k, velocity_limited, True, True)

    if v1 == 0.0 and w1 == 0.0:
        # Stopping: decelerate along the current arc with one common factor.
        scale = 1.0
        if v_prev != 0.0:
            scale = min(scale, dv_max / abs(v_prev))
        if w_prev != 0.0:
            scale = min(scale, dw_max / abs(w_prev))
        keep = max(0.0, 1.0 - scale)
        return LimitedCommand(v_prev * keep, w_prev * keep, velocity_limited, True, True)

    v2 = v_prev + max(-dv_max, min(dv_max, v1 - v_prev))
    w2 = w_prev + max(-dw_max, min(dw_max, w1 - w_prev))
    return LimitedCommand(v2, w2, velocity_limited, True, False)

"""What the supervisor reads: the estimate with its standard deviations, staleness and counts. Pure."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

#: sensors whose staleness is always reported ("gnss": position fixes; "gnss_heading": HDT, reported
#: once seen or when expected; "gnss_course": RMC course, counted in rejections only)
CORE_SENSORS = ("odometry", "gyro", "gnss")


@dataclass(slots=True)  # not frozen: a frozen __init__ costs ~8x in the tick
class PoseEstimate:
    """The estimate at time ``t`` [s], with what the supervisor needs to trust it or not."""

    t: float
    x: float  # [m] east
    y: float  # [m] north
    theta: float  # [rad] (-pi, pi]
    v: float  # [m/s]
    w: float  # [rad/s]
    gyro_bias: float  # [rad/s]
    sigma_xy: float  # [m] position std along the worst horizontal axis (inf until ready)
    sigma_theta: float  # [rad] heading std (inf until ready)
    ready: bool
    stale: tuple[str, ...]  # sensors silent past their timeout
    rejections: dict[str, int]  # measurements refused by the gate, by sensor
    dropped: dict[str, int]  # measurements not used, by reason (non_finite, late, quality, ...)

    @property
    def gnss_stale(self) -> bool:
        return "gnss" in self.stale


def horizontal_sigma(var_x: float, cov_xy: float, var_y: float) -> float:
    """[m] the position std along the worst horizontal axis: the square root of the larger
    eigenvalue of [[var_x, cov_xy], [cov_xy, var_y]] (closed form of a symmetric 2 x 2)."""
    half_sum, half_diff = 0.5 * (var_x + var_y), 0.5 * (var_x - var_y)
    return math.sqrt(max(0.0, half_sum + math.hypot(half_diff, cov_xy)))


def stale_sensors(
    t: float, last_applied: Mapping[str, float], timeouts: Mapping[str, float], expect_heading: bool
) -> tuple[str, ...]:
    """Sensors none of whose measurements was applied within its timeout before ``t`` [s]: always
    the core ones, ``gnss_heading`` once one was applied or when ``expect_heading``."""
    sensors = CORE_SENSORS + (("gnss_heading",) if expect_heading or "gnss_heading" in last_applied else ())
    out = []
    for name in sensors:
        last = last_applied.get(name)
        if last is None or t - last > timeouts[name]:
            out.append(name)
    return tuple(out)

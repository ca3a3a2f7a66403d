"""The reference a tracker follows: a time-parametrised planar trajectory."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np


@dataclass(slots=True)  # not frozen: a frozen __init__ costs ~5x in the tick
class ReferenceSample:
    """The reference at one time, ENU frame.

    x, y [m]; theta [rad] path heading; vx, vy [m/s] (x_d', y_d' of Eq. 7); v [m/s] speed;
    w [rad/s] heading rate; ax, ay [m/s^2].
    """

    x: float
    y: float
    theta: float
    vx: float
    vy: float
    v: float
    w: float
    ax: float
    ay: float


class Trajectory(Protocol):
    """A reference trajectory: position, velocity and heading at any time t [s]."""

    @property
    def duration(self) -> float:
        """The time [s] at which the reference ends (it holds still afterwards)."""

    def sample(self, t: float) -> ReferenceSample:
        """The reference at time t [s]. Paths clamp t to [0, duration] (at rest at the end); the
        analytic paper sine is defined for every t, so a longer horizon keeps following it."""

    def path_points(self, step: float) -> np.ndarray:
        """The path as an (N, 2) array of points about ``step`` [m] apart, start to end."""


def sample_from_motion(
    x: float, y: float, vx: float, vy: float, ax: float, ay: float, theta_at_rest: float = 0.0
) -> ReferenceSample:
    """A ReferenceSample from position, velocity and acceleration; heading and its rate follow.

    theta = atan2(vy, vx), w = (vx ay - vy ax) / v^2; at rest the heading is ``theta_at_rest``.
    """
    v2 = vx * vx + vy * vy
    if v2 > 0.0:
        theta = math.atan2(vy, vx)
        w = (vx * ay - vy * ax) / v2
    else:
        theta, w = theta_at_rest, 0.0
    return ReferenceSample(x, y, theta, vx, vy, math.sqrt(v2), w, ax, ay)

"""A path driven at a set speed: arc length as a function of time (trapezoidal speed profile)."""

from __future__ import annotations

import math

import numpy as np

from orchard_hil.trajectory.base import ReferenceSample
from orchard_hil.trajectory.segments import SegmentPath


class PathTrajectory:
    """``path`` driven at ``speed`` [m/s]; ``acceleration`` [m/s^2] > 0 ramps up from rest at the
    start and down to rest at the end, 0 drives at full speed from t = 0 to the end."""

    def __init__(self, path: SegmentPath, speed: float, acceleration: float = 0.0) -> None:
        if not speed > 0:
            raise ValueError(f"path speed must be > 0, got {speed}")
        self.path = path
        self.speed = speed
        self.acceleration = acceleration
        length = path.length
        if acceleration > 0:
            d_acc = speed * speed / (2.0 * acceleration)
            if 2.0 * d_acc > length:  # triangular profile: never reaches full speed
                self._v_peak = math.sqrt(length * acceleration)
                self._t_acc = self._v_peak / acceleration
                self._t_cruise = 0.0
            else:
                self._v_peak = speed
                self._t_acc = speed / acceleration
                self._t_cruise = (length - 2.0 * d_acc) / speed
        else:
            self._v_peak, self._t_acc, self._t_cruise = speed, 0.0, length / speed
        self._duration = 2.0 * self._t_acc + self._t_cruise

    @property
    def duration(self) -> float:
        return self._duration

    def _progress(self, t: float) -> tuple[float, float, float]:
        """(s [m], s' [m/s], s'' [m/s^2]) at time t."""
        a, vp, ta, tc = self.acceleration, self._v_peak, self._t_acc, self._t_cruise
        if t <= 0.0:
            return 0.0, (0.0 if ta > 0 else vp), (a if ta > 0 else 0.0)
        if t < ta:
            return 0.5 * a * t * t, a * t, a
        d_acc = 0.5 * a * ta * ta
        if t < ta + tc:
            return d_acc + vp * (t - ta), vp, 0.0
        if t < self._duration:
            tr = self._duration - t
            return self.path.length - 0.5 * a * tr * tr, a * tr, -a
        return self.path.length, 0.0, 0.0

    def sample(self, t: float) -> ReferenceSample:
        s, sd, sdd = self._progress(t)
        x, y, th, k = self.path.at(s)
        c, sn = math.cos(th), math.sin(th)
        vx, vy = sd * c, sd * sn
        curv = sd * sd * k
        return ReferenceSample(x, y, th, vx, vy, sd, sd * k, sdd * c - curv * sn, sdd * sn + curv * c)

    def path_points(self, step: float) -> np.ndarray:
        return self.path.points(step)

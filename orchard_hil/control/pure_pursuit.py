"""Regulated pure pursuit, the baseline tracker (after Nav2's RegulatedPurePursuitController).

Macenski et al., "Regulated Pure Pursuit for Robot Path Tracking", Autonomous Robots 2023:
- lookahead distance scaled with speed: L = clamp(|v| * lookahead_time, min, max);
- the carrot is where the circle of radius L around the robot leaves the path ahead of the
  closest point; curvature kappa = 2 y_r / d^2 with (x_r, y_r) the carrot in the robot frame;
- curvature-regulated speed: below ``regulated_min_radius`` the speed scales with the radius,
  floored at ``regulated_min_speed``; within ``approach_distance`` of the end it scales with the
  remaining distance, floored at ``min_approach_speed``;
- rotate in place when the carrot is more than ``rotate_min_angle`` off the heading.

The desired speed is the reference's speed at the current time; with ``schedule_gain`` = 0 (the
default, Nav2's behaviour) it tracks the path, not the time-indexed point, and falls behind the
schedule wherever it slows down: compare it on cross-track error. ``schedule_gain`` > 0 adds
gain * (arc-length lag behind the reference point) to the desired speed.
"""

from __future__ import annotations

import math

import numpy as np

from orchard_hil.control.angles import wrap
from orchard_hil.control.config import PURE_PURSUIT_NAME, PurePursuitConfig
from orchard_hil.control.types import REJECTED_INPUT, ControlOutput, Diagnostics, Pose, finite_inputs
from orchard_hil.errors import OrchardHilError
from orchard_hil.trajectory.base import ReferenceSample


class RegulatedPurePursuit:
    """The RPP baseline behind the :class:`~orchard_hil.control.types.Controller` interface."""

    name = PURE_PURSUIT_NAME
    has_surfaces = False  #: s1-s3 and p1-p3 in its diagnostics are 0: it has no sliding surfaces

    def __init__(self, config: PurePursuitConfig, path: np.ndarray) -> None:
        pts = np.asarray(path, dtype=float)
        if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < 2:
            raise OrchardHilError(
                f"pure pursuit: the path needs at least 2 points (N, 2), got shape {pts.shape}"
            )
        self.config = config
        self.path = pts
        seg = np.hypot(*np.diff(pts, axis=0).T)
        self._arc = np.concatenate(([0.0], np.cumsum(seg)))
        spacing = max(float(np.median(seg)), 1e-6)
        self._window = int(math.ceil(config.search_distance / spacing)) + 2
        self.reset()

    def reset(self) -> None:
        self._index = 0
        self._ref_index = 0
        self._v_prev: float | None = None

    def _closest(self, x: float, y: float, lo: int) -> int:
        """Index of the path point nearest (x, y) within the search window from ``lo``."""
        hi = min(len(self.path), lo + self._window)
        d = self.path[lo:hi] - (x, y)
        return lo + int(np.argmin(np.einsum("ij,ij->i", d, d)))

    def _carrot(self, x: float, y: float, i: int, lookahead: float) -> tuple[float, float]:
        """The first point ahead of index i at distance >= lookahead (interpolated), else the end."""
        pts = self.path
        hi = min(len(pts), i + self._window)
        d = np.hypot(pts[i:hi, 0] - x, pts[i:hi, 1] - y)
        beyond = np.nonzero(d >= lookahead)[0]
        if len(beyond) == 0:
            return float(pts[hi - 1, 0]), float(pts[hi - 1, 1])
        j = i + int(beyond[0])
        if j == i:
            return float(pts[j, 0]), float(pts[j, 1])
        # circle-segment intersection between pts[j-1] (inside) and pts[j] (outside)
        ax, ay = pts[j - 1, 0] - x, pts[j - 1, 1] - y
        bx, by = pts[j, 0] - ax - x, pts[j, 1] - ay - y
        qa = bx * bx + by * by
        qb = 2.0 * (ax * bx + ay * by)
        qc = ax * ax + ay * ay - lookahead * lookahead
        u = (-qb + math.sqrt(max(qb * qb - 4.0 * qa * qc, 0.0))) / (2.0 * qa) if qa > 0 else 1.0
        u = min(max(u, 0.0), 1.0)
        return float(x + ax + u * bx), float(y + ay + u * by)

    def applied(self, v: float, w: float) -> tuple[bool, bool]:
        """Nothing to hold: pure pursuit has no integral state. (The next step's lookahead uses the
        speed it asked for, as Nav2's RPP does.)"""
        return False, False

    def step(self, pose: Pose, ref: ReferenceSample, dt: float) -> ControlOutput:
        if not finite_inputs(pose, dt):
            return REJECTED_INPUT
        c = self.config
        x, y, th = pose.x, pose.y, pose.theta
        i = self._index = self._closest(x, y, self._index)
        v_desired = ref.v
        if c.schedule_gain > 0.0:
            self._ref_index = self._closest(ref.x, ref.y, self._ref_index)
            lag = float(self._arc[self._ref_index] - self._arc[i])  # [m] behind the reference point
            v_desired = max(v_desired + c.schedule_gain * lag, 0.0)
        speed = abs(self._v_prev) if self._v_prev is not None else v_desired
        lookahead = min(max(speed * c.lookahead_time, c.min_lookahead), c.max_lookahead)
        cx, cy = self._carrot(x, y, i, lookahead)
        dx, dy = cx - x, cy - y
        ct, st = math.cos(th), math.sin(th)
        xr = ct * dx + st * dy
        yr = -st * dx + ct * dy
        d2 = xr * xr + yr * yr
        angle = math.atan2(yr, xr)
        remaining = float(self._arc[-1] - self._arc[i])
        if d2 < 1e-12:
            v, w = 0.0, 0.0
        elif c.rotate_to_heading and abs(angle) > c.rotate_min_angle:
            v, w = 0.0, math.copysign(c.rotate_speed, angle)
        else:
            kappa = 2.0 * yr / d2
            v = v_desired
            if abs(kappa) > 1.0 / c.regulated_min_radius:
                v = max(
                    v * (1.0 / abs(kappa)) / c.regulated_min_radius, min(c.regulated_min_speed, v_desired)
                )
            if remaining < c.approach_distance:
                v = (
                    max(v * remaining / c.approach_distance, c.min_approach_speed)
                    if remaining > 1e-3
                    else 0.0
                )
            w = v * kappa
        self._v_prev = v
        theta_d = wrap(th + angle)
        diag = Diagnostics(
            x - ref.x,
            y - ref.y,
            wrap(th - theta_d),
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
            theta_d,
            0.0,
            v * ct,
            v * st,
        )
        return ControlOutput(v, w, diag)

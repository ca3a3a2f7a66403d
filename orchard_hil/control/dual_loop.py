"""The dual-loop sliding-mode tracker (CONTROLLER.md section 7, Eq. 8-12, 32-36).

Outer loop (position): u1 = x_d' - g1(x_e) + u_r(s1), u2 = y_d' - g2(y_e) + u_r(s2) (Eq. 32, 33,
written per surface as u = ref' + (u_r(s) - g(e)) / c), v = sqrt(u1^2 + u2^2) and
theta_d = atan2(u2, u1) (Eq. 8, 9). Inner loop (heading): w = theta_d' - g3(theta_e) + u_r(s3)
(Eq. 35, 36) with theta_d' from the Eq. (13) differentiator.

Scalar ``math`` only: one step is a few dozen floating-point operations.
"""

from __future__ import annotations

import math
from typing import Callable

from orchard_hil.control.angles import wrap
from orchard_hil.control.differentiator import LinearDifferentiator
from orchard_hil.control.surfaces import Surface
from orchard_hil.control.types import REJECTED_INPUT, ControlOutput, Diagnostics, Pose, finite_inputs
from orchard_hil.trajectory.base import ReferenceSample


class DualLoopController:
    """Sliding-mode tracker built from three surfaces and three reaching laws (x, y, theta)."""

    def __init__(self, name: str, surfaces: tuple[Surface, Surface, Surface],
                 laws: tuple[Callable[[float], float], Callable[[float], float], Callable[[float], float]],
                 differentiator: LinearDifferentiator) -> None:
        self.name = name
        self.surfaces = surfaces
        self.laws = laws
        self.differentiator = differentiator

    def reset(self) -> None:
        for surface in self.surfaces:
            surface.reset()
        self.differentiator.reset()

    def step(self, pose: Pose, ref: ReferenceSample, dt: float) -> ControlOutput:
        if not finite_inputs(pose, dt):
            return REJECTED_INPUT
        sx, sy, sth = self.surfaces
        rx, ry, rth = self.laws
        # Outer loop, Eq. (10, 32, 33)
        x_e = pose.x - ref.x
        y_e = pose.y - ref.y
        s1, g1, p1 = sx.update(x_e, dt)
        s2, g2, p2 = sy.update(y_e, dt)
        u1 = ref.vx + (rx(s1) - g1) / sx.gain
        u2 = ref.vy + (ry(s2) - g2) / sy.gain
        # Eq. (8, 9)
        v = math.sqrt(u1 * u1 + u2 * u2)
        theta_d = math.atan2(u2, u1)
        # Inner loop, Eq. (10, 13, 35, 36)
        theta_e = wrap(pose.theta - theta_d)
        dtheta_d = self.differentiator.update(theta_d, dt)
        s3, g3, p3 = sth.update(theta_e, dt)
        w = dtheta_d + (rth(s3) - g3) / sth.gain
        return ControlOutput(v, w, Diagnostics(x_e, y_e, theta_e, s1, s2, s3, p1, p2, p3,
                                               theta_d, dtheta_d, u1, u2))

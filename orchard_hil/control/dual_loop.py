"""The dual-loop sliding-mode tracker (docs/CONTROL_LAW.md section 7, Eq. 8-12, 32-36).

Outer loop (position): u1 = x_d' - g1(x_e) + u_r(s1), u2 = y_d' - g2(y_e) + u_r(s2) (Eq. 32, 33,
written per surface as u = ref' + (u_r(s) - g(e)) / c), v = sqrt(u1^2 + u2^2) and
theta_d = atan2(u2, u1) (Eq. 8, 9). Inner loop (heading): w = theta_d' - g3(theta_e) + u_r(s3)
(Eq. 35, 36) with theta_d' from the Eq. (13) differentiator.

Anti-windup (a deployment choice beyond the paper): the paper applies no limits (docs/CONTROL_LAW.md
section 7); a deployed loop limits (v, w) in a separate stage after the law, and while that stage
scales the command down the integrals of Eq. (20, 21) keep integrating g(e) as if the commanded
motion happened. On the emulated chassis s1, s2 wound up to +-30 and v_raw reached 47 m/s before the
robot overshot by metres. :meth:`DualLoopController.applied` takes the command that was actually sent;
where it differs from the law's, the channels behind it hold their surface value
(:meth:`~orchard_hil.control.surfaces.TvitsmSurface.hold`): v -> s1, s2 (the virtual velocity
(u1, u2) of Eq. 8 was not realised), w -> s3. With no limit acting it changes nothing, so the paper's
scenarios give the same numbers with it on or off.

Heading hold at low speed (also beyond the paper): theta_d = atan2(u2, u1) (Eq. 9) is defined
only where (u1, u2) != 0 (the paper requires u1 != 0). Where the reference comes to rest and the robot
is on it, (u1, u2) is the outer loop's reaction to centimetres of estimate noise and its direction
turns at random: on the emulated chassis theta_e swung by +-2 rad and w_raw reached 190 rad/s in the
last half second of ci_short. Below ``heading_hold_speed`` [m/s] theta_d keeps its last value; choose
it above the outer loop's response to the estimate noise (ci_short: 0.1 m/s). The default 0 never
holds (the paper's law).

No turn-round at rest (also beyond the paper; docs/CONTROL_LAW.md section 2, Eq. R1-R2): v >= 0 in
Eq. (9), so where the robot is ahead of a reference coming to rest, (u1, u2) points backwards and
theta_d turns by pi: on the heavy chassis at the end of ci_short theta_e jumped from ~-0.25 to
~+3.1 rad and the robot began to spin round at the end of its row. Where the reference's speed is
below ``rest_guard_speed`` [m/s] and Eq. (9)'s theta_d lies more than pi/2 from the robot's heading,
theta_d is held (the last one, or the heading itself if that lies more than pi/2 away) and v is the
requested velocity's component along it, clamped at 0: the robot stops short instead of turning
round. The outer surfaces hold meanwhile (with ``anti_windup``: the requested motion is not made).
The default 0 never engages (the paper's law, bit for bit).

Actuator lag (beyond the paper; docs/CONTROL_LAW.md section 18): Eq. (36) asks for a yaw rate the chassis
reaches only through its wheel loops' first-order lag. With ``lag_time_constant`` tau > 0 the command
leads the law's rate by Eq. (D11) (:func:`~orchard_hil.control.delay.lag_lead`), so the lagging
actual rate follows it (Eq. D7-D10). The default 0 sends the law's rate (the paper's law, bit for bit).

Scalar ``math`` only: one step is a few dozen floating-point operations.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from orchard_hil.control.angles import wrap
from orchard_hil.control.delay import lag_lead
from orchard_hil.control.differentiator import LinearDifferentiator
from orchard_hil.control.surfaces import Surface
from orchard_hil.control.types import REJECTED_INPUT, ControlOutput, Diagnostics, Pose, finite_inputs
from orchard_hil.trajectory.base import ReferenceSample


class DualLoopController:
    """Sliding-mode tracker built from three surfaces and three reaching laws (x, y, theta)."""

    def __init__(
        self,
        name: str,
        surfaces: tuple[Surface, Surface, Surface],
        laws: tuple[Callable[[float], float], Callable[[float], float], Callable[[float], float]],
        differentiator: LinearDifferentiator,
        anti_windup: bool = True,
        heading_hold_speed: float = 0.0,
        lag_time_constant: float = 0.0,
        rest_guard_speed: float = 0.0,
    ) -> None:
        self.name = name
        self.surfaces = surfaces
        self.laws = laws
        self.differentiator = differentiator
        self.anti_windup = anti_windup
        self.heading_hold_speed = heading_hold_speed  # [m/s]
        self.lag_time_constant = lag_time_constant  # [s] tau of Eq. (D1); 0: no lead
        self.rest_guard_speed = rest_guard_speed  # [m/s] Eq. (R1); 0: never
        self.reset()

    def reset(self) -> None:
        for surface in self.surfaces:
            surface.reset()
        self.differentiator.reset()
        self._last: tuple[float, float] | None = None  # (v, w) of the last step, until applied() sees it
        self._theta_d: float | None = None  # [rad] the last heading command
        self._w_law: float | None = None  # [rad/s] the law's yaw rate (Eq. 36) of the last step

    def applied(self, v: float, w: float) -> tuple[bool, bool]:
        """The command (v [m/s], w [rad/s]) the limits stage passed on for the last :meth:`step`.

        Where it differs from what the law asked for, that loop's surfaces hold their value (anti-windup,
        see the module docstring): v -> s1, s2, w -> s3. Returns (outer held, inner held). A second
        call for the same step, a call before any step, or ``anti_windup = false`` changes nothing.
        """
        last, self._last = self._last, None
        if last is None or not self.anti_windup:
            return False, False
        outer = _differs(v, last[0])
        inner = _differs(w, last[1])
        sx, sy, sth = self.surfaces
        if outer:
            sx.hold()
            sy.hold()
        if inner:
            sth.hold()
        return outer, inner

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
        # Eq. (8, 9); below heading_hold_speed the direction of (u1, u2) is noise: keep the last one
        v = math.sqrt(u1 * u1 + u2 * u2)
        theta_9 = math.atan2(u2, u1)
        held = self._theta_d
        if (
            math.hypot(ref.vx, ref.vy) < self.rest_guard_speed
            and abs(wrap(theta_9 - pose.theta)) > _QUARTER_TURN
        ):  # Eq. (R1, R2): with the reference (nearly) at rest, never turn round to reach it
            theta_d = (
                held if held is not None and abs(wrap(held - pose.theta)) <= _QUARTER_TURN else pose.theta
            )
            v = max(0.0, u1 * math.cos(theta_d) + u2 * math.sin(theta_d))
            if self.anti_windup:  # the outer loop's (u1, u2) is not made: do not integrate toward it
                sx.hold()
                sy.hold()
        elif v < self.heading_hold_speed and held is not None:
            theta_d = held
        else:
            theta_d = theta_9
        self._theta_d = theta_d
        # Inner loop, Eq. (10, 13, 35, 36)
        theta_e = wrap(pose.theta - theta_d)
        dtheta_d = self.differentiator.update(theta_d, dt)
        s3, g3, p3 = sth.update(theta_e, dt)
        w = dtheta_d + (rth(s3) - g3) / sth.gain
        if self.lag_time_constant > 0.0:  # Eq. (D11): lead the lag of the wheel loops
            previous, self._w_law = self._w_law, w
            w = lag_lead(w, previous, dt, self.lag_time_constant)
        self._last = (v, w)
        return ControlOutput(
            v, w, Diagnostics(x_e, y_e, theta_e, s1, s2, s3, p1, p2, p3, theta_d, dtheta_d, u1, u2)
        )


_QUARTER_TURN = 0.5 * math.pi  # [rad] Eq. (R1): the most the guard lets theta_d lie from the heading


def _differs(applied: float, requested: float) -> bool:
    """True when the limits stage changed a command by more than rounding (or made it non-finite)."""
    return not abs(applied - requested) <= 1e-9 * (1.0 + abs(requested))

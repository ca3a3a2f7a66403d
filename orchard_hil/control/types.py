"""The values a controller takes and returns, and the interface every tracker implements."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

from orchard_hil.trajectory.base import ReferenceSample


@dataclass(slots=True)  # not frozen: a frozen __init__ costs ~8x in the tick
class Pose:
    """Planar pose in the local ENU frame: x [m] east, y [m] north, theta [rad] from east, CCW."""

    x: float
    y: float
    theta: float


@dataclass(slots=True)  # not frozen: a frozen __init__ costs ~8x in the tick
class Diagnostics:
    """What one controller step computed (docs/CONTROL_LAW.md Eq. 8-12, 15-21, 32-36).

    x_e, y_e [m], theta_e [rad]: errors (Eq. 10); s1, s2, s3: surface values; p1, p2, p3: the
    exponents in use (Eq. 16; fixed for the comparison surfaces); theta_d [rad]: heading command
    (Eq. 9); dtheta_d [rad/s]: its derivative from the differentiator (Eq. 13); u1, u2 [m/s]:
    virtual velocities of the outer loop (Eq. 8, 32, 33).
    """

    x_e: float
    y_e: float
    theta_e: float
    s1: float
    s2: float
    s3: float
    p1: float
    p2: float
    p3: float
    theta_d: float
    dtheta_d: float
    u1: float
    u2: float


@dataclass(slots=True)  # not frozen: a frozen __init__ costs ~8x in the tick
class ControlOutput:
    """A body velocity command, v [m/s] forward and w [rad/s] CCW, with its diagnostics.

    No limits are applied here: limiting is a separate stage after the law (docs/CONTROL_LAW.md section 12).
    """

    v: float
    w: float
    diagnostics: Diagnostics


_NAN = float("nan")

#: What a controller returns for a non-finite pose or dt: a non-finite command (so the supervisor
#: stops the robot) while its state (integrals, differentiator) is left as it was.
REJECTED_INPUT = ControlOutput(_NAN, _NAN, Diagnostics(*([_NAN] * 13)))


def finite_inputs(pose: Pose, dt: float) -> bool:
    """True when the pose and dt a controller is given are all finite (and dt >= 0)."""
    isfinite = math.isfinite
    return isfinite(pose.x) and isfinite(pose.y) and isfinite(pose.theta) and isfinite(dt) and dt >= 0.0


class Controller(Protocol):
    """A trajectory tracker: pose and reference in, (v, w) out. Pure: no clock, no I/O."""

    name: str

    def reset(self) -> None:
        """Forget all state (integrals, differentiator, initial errors)."""

    def step(self, pose: Pose, ref: ReferenceSample, dt: float) -> ControlOutput:
        """One tick; ``dt`` [s] is the time since the previous step (ignored on the first).

        A non-finite pose or dt returns :data:`REJECTED_INPUT` and leaves the state untouched."""

    def applied(self, v: float, w: float) -> tuple[bool, bool]:
        """The command the limits stage actually sent for the last :meth:`step` (anti-windup feedback).

        Returns which loops (outer: v, inner: w) were found limited and held. Optional to call: a
        loop without limits never calls it and gets the unlimited law."""

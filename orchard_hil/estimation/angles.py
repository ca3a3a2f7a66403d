"""Angle wrapping to (-pi, pi], the convention of the whole product."""

from __future__ import annotations

import math

TWO_PI = 2.0 * math.pi


def wrap_angle(a: float) -> float:
    """``a`` [rad] wrapped to (-pi, pi] (math.remainder is exact; -pi maps to +pi)."""
    w = math.remainder(a, TWO_PI)
    return math.pi if w == -math.pi else w

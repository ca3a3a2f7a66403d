"""Angle wrapping to (-pi, pi], the convention of every angle in orchard-hil."""

from __future__ import annotations

import math

TWO_PI = 2.0 * math.pi


def wrap(angle: float) -> float:
    """``angle`` [rad] wrapped to (-pi, pi]; -pi maps to +pi.

    >>> wrap(3 * math.pi) == math.pi and wrap(-math.pi) == math.pi
    True
    """
    r = math.remainder(angle, TWO_PI)  # in [-pi, pi]
    return math.pi if r == -math.pi else r

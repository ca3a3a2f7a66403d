"""The sinusoidal saturation switching function with boundary layer B (docs/CONTROL_LAW.md Eq. 22)."""

from __future__ import annotations

import math


def sat_sin(s: float, boundary: float) -> float:
    """f(s), Eq. (22): 1 for s >= B, sin(pi s / (2 B)) inside the layer, -1 for s <= -B.

    Continuous, odd and |f| <= 1; ``boundary`` is B > 0.
    """
    if s >= boundary:
        return 1.0
    if s <= -boundary:
        return -1.0
    return math.sin(0.5 * math.pi * s / boundary)

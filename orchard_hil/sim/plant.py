"""The unicycle plant (docs/CONTROL_LAW.md Eq. 6, 12) and the paper's heading disturbance. Pure.

x' = v cos(theta), y' = v sin(theta), theta' = w + d(t), integrated with classic RK4 while the
command (v, w) is held.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class SineDisturbance:
    """d(t) = amplitude sin(2 pi frequency t) for start <= t <= end, else 0 [rad/s] (Eq. 12;
    the bypass run: 0.5 sin(2 pi t) on 35 s..45 s, so |d| <= M = 0.5)."""

    amplitude: float
    frequency: float
    start: float
    end: float

    def __call__(self, t: float) -> float:
        if self.start <= t <= self.end:
            return self.amplitude * math.sin(2.0 * math.pi * self.frequency * t)
        return 0.0


def rk4_unicycle(
    x: float,
    y: float,
    theta: float,
    v: float,
    w: float,
    t: float,
    h: float,
    d: Callable[[float], float] | None = None,
) -> tuple[float, float, float]:
    """One RK4 step of length h [s] from time t [s] of Eq. (6) with theta' = w + d(t) (d None: 0)."""
    h2 = 0.5 * h
    d0, dm, d1 = (d(t), d(t + h2), d(t + h)) if d is not None else (0.0, 0.0, 0.0)
    k1x, k1y, k1t = v * math.cos(theta), v * math.sin(theta), w + d0
    th = theta + h2 * k1t
    k2x, k2y, k2t = v * math.cos(th), v * math.sin(th), w + dm
    th = theta + h2 * k2t
    k3x, k3y, k3t = v * math.cos(th), v * math.sin(th), w + dm
    th = theta + h * k3t
    k4x, k4y, k4t = v * math.cos(th), v * math.sin(th), w + d1
    h6 = h / 6.0
    return (
        x + h6 * (k1x + 2.0 * (k2x + k3x) + k4x),
        y + h6 * (k1y + 2.0 * (k2y + k3y) + k4y),
        theta + h6 * (k1t + 2.0 * (k2t + k3t) + k4t),
    )

"""Paths made of constant-curvature pieces (lines and circular arcs), parametrised by arc length.

Heading is continuous across pieces when each starts where and how the previous one ends, which
the builders (bypass rows, filleted waypoints) guarantee.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, slots=True)
class Segment:
    """A piece of path from (x0, y0) with heading theta0 [rad], ``length`` [m], curvature
    ``kappa`` [1/m] (0: a line; > 0 turns left)."""

    x0: float
    y0: float
    theta0: float
    length: float
    kappa: float

    def at(self, s: float) -> tuple[float, float, float]:
        """(x, y, theta) at arc length s [m] from this piece's start."""
        th0, k = self.theta0, self.kappa
        if k == 0.0:
            return self.x0 + s * math.cos(th0), self.y0 + s * math.sin(th0), th0
        th = th0 + k * s
        return (
            self.x0 + (math.sin(th) - math.sin(th0)) / k,
            self.y0 - (math.cos(th) - math.cos(th0)) / k,
            th,
        )

    def end(self) -> tuple[float, float, float]:
        return self.at(self.length)


class SegmentPath:
    """A chain of :class:`Segment` pieces, queried by arc length from the start."""

    def __init__(self, segments: list[Segment]) -> None:
        if not segments:
            raise ValueError("a path needs at least one segment")
        self.segments = segments
        self.starts = [0.0]
        for seg in segments:
            self.starts.append(self.starts[-1] + seg.length)
        self.length = self.starts[-1]

    def at(self, s: float) -> tuple[float, float, float, float]:
        """(x, y, theta, kappa) at arc length s [m], clamped to [0, length]."""
        s = min(max(s, 0.0), self.length)
        i = min(bisect.bisect_right(self.starts, s) - 1, len(self.segments) - 1)
        seg = self.segments[i]
        x, y, th = seg.at(s - self.starts[i])
        return x, y, math.remainder(th, 2.0 * math.pi), seg.kappa

    def points(self, step: float) -> np.ndarray:
        """(N, 2) points at most ``step`` [m] apart along the path, both ends included."""
        n = int(math.ceil(self.length / step)) + 1
        return np.array([self.at(s)[:2] for s in np.linspace(0.0, self.length, n)])


def chain(x0: float, y0: float, theta0: float, pieces: list[tuple[float, float]]) -> list[Segment]:
    """Segments from a start pose and (length [m], kappa [1/m]) pairs, each starting at the
    previous one's end."""
    out = []
    x, y, th = x0, y0, theta0
    for length, kappa in pieces:
        seg = Segment(x, y, th, length, kappa)
        out.append(seg)
        x, y, th = seg.end()
    return out

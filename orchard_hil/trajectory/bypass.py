"""The bypass path of the paper's section 3.2 (docs/CONTROL_LAW.md section 9 fixes the geometry).

Straight rows along +y / -y joined by semicircles of radius spacing / 2, advancing in +x:
by default 8 rows of 20 m, 2 m apart, from (2, 2): x from 2 to 16, y from 2 to 22.
"""

from __future__ import annotations

import math

from orchard_hil.trajectory.path_trajectory import PathTrajectory
from orchard_hil.trajectory.segments import SegmentPath, chain


def bypass_path(
    start: tuple[float, float] = (2.0, 2.0), rows: int = 8, row_length: float = 20.0, row_spacing: float = 2.0
) -> SegmentPath:
    """The serpentine: ``rows`` rows of ``row_length`` [m], ``row_spacing`` [m] apart."""
    r = 0.5 * row_spacing
    pieces: list[tuple[float, float]] = []
    for i in range(rows):
        pieces.append((row_length, 0.0))
        if i < rows - 1:
            turn = -1.0 if i % 2 == 0 else 1.0  # up a row: turn right (clockwise) into the next
            pieces.append((math.pi * r, turn / r))
    return SegmentPath(chain(start[0], start[1], 0.5 * math.pi, pieces))


def bypass(
    start: tuple[float, float] = (2.0, 2.0),
    rows: int = 8,
    row_length: float = 20.0,
    row_spacing: float = 2.0,
    speed: float = 1.0,
    acceleration: float = 0.0,
) -> PathTrajectory:
    """The bypass reference driven at ``speed`` [m/s] (1.0: docs/CONTROL_LAW.md's choice)."""
    return PathTrajectory(bypass_path(start, rows, row_length, row_spacing), speed, acceleration)

"""The paper's sine reference (docs/CONTROL_LAW.md section 9, Eq. 48).

x_d = t + 1, y_d = sin(0.5 x_d) + 0.5 x_d + 1, so x_d' = 1, y_d' = 0.5 cos(0.5 x_d) + 0.5,
y_d'' = -0.25 sin(0.5 x_d).
"""

from __future__ import annotations

import math

import numpy as np

from orchard_hil.trajectory.base import ReferenceSample, sample_from_motion


class PaperSine:
    """Eq. (48) over ``duration`` [s] (20 s by default, docs/CONTROL_LAW.md's choice)."""

    def __init__(self, duration: float = 20.0) -> None:
        self._duration = duration

    @property
    def duration(self) -> float:
        return self._duration

    def sample(self, t: float) -> ReferenceSample:
        xd = t + 1.0
        c, s = math.cos(0.5 * xd), math.sin(0.5 * xd)
        return sample_from_motion(xd, s + 0.5 * xd + 1.0, 1.0, 0.5 * c + 0.5, 0.0, -0.25 * s)

    def path_points(self, step: float) -> np.ndarray:
        # speed <= sqrt(2) [m/s], so time samples step / sqrt(2) apart are <= step apart
        n = int(math.ceil(self._duration * math.sqrt(2.0) / step)) + 1
        xd = np.linspace(0.0, self._duration, n) + 1.0
        return np.column_stack((xd, np.sin(0.5 * xd) + 0.5 * xd + 1.0))


def paper_sine(duration: float = 20.0) -> PaperSine:
    """The section 3.1 reference, Eq. (48)."""
    return PaperSine(duration)

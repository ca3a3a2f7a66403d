"""The estimation seams the tick is built on: what it needs of an estimator and of a GNSS input.

:class:`~orchard_hil.estimation.PoseEstimator` and :class:`~orchard_hil.estimation.GnssInput` are the
implementations; a test or a what-if run may put any object with these methods in their place.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Protocol

from orchard_hil.estimation.observations import GnssObservation
from orchard_hil.estimation.quality import PoseEstimate


class Estimator(Protocol):
    """Measurements in (each with its arrival time [s]), a pose estimate at any time out. No clock."""

    def update_odometry(self, t: float, v_left: float, v_right: float, /) -> object:
        """Wheel surface speeds [m/s]."""
        ...

    def update_gyro(self, t: float, yaw_rate: float, /) -> object:
        """Yaw rate [rad/s]."""
        ...

    def update_gnss(self, t: float, observation: GnssObservation, /) -> object:
        """One parsed GNSS observation."""
        ...

    def update_chassis(self, t: float, v_left: float, v_right: float, yaw_rate: float, /) -> object:
        """Odometry and gyro of one telemetry cycle at once (as ``update_odometry``, ``update_gyro``)."""
        ...

    def update_gnss_epoch(self, t: float, observations: Sequence[GnssObservation], /) -> object:
        """The observations parsed from one chunk at once (as ``update_gnss`` for each)."""
        ...

    def estimate(self, t: float, /) -> PoseEstimate:
        """The estimate predicted to ``t`` [s], with what the supervisor needs to trust it."""
        ...


class GnssSource(Protocol):
    """Raw receiver bytes in, parsed observations out (partial sentences kept for the next chunk)."""

    def feed(self, chunk: bytes, t_arrival: float, /) -> Iterable[GnssObservation]: ...

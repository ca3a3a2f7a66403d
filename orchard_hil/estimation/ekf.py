"""filterpy's ExtendedKalmanFilter with the unicycle prediction and gated updates.

``predict_x`` is overridden with the nonlinear motion of :mod:`models` and ``F`` is set to its
Jacobian at the prior state before each step (filterpy's own ``predict_x`` is linear, ``F x + B u``).
Every measurement is first gated: its innovation y = z - h(x) (angle-wrapped where it is an angle)
and covariance S = H P H^T + R are tested on the squared Mahalanobis distance (:mod:`gating`), with
the same expressions filterpy evaluates, so the verdict is the one filterpy's own y and S would give.
Only an accepted measurement goes through filterpy's ``update`` (Joseph form); a rejected one
never touches x and P, so nothing has to be copied before nor rolled back after.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter

from orchard_hil.control.angles import wrap as wrap_angle
from orchard_hil.estimation import models
from orchard_hil.estimation.gating import mahalanobis_squared

Residual = Callable[[np.ndarray, np.ndarray], np.ndarray]


class UnicycleEKF(ExtendedKalmanFilter):
    """The 6-state filter of :mod:`models` (state layout there). No clock: dt is passed in."""

    x: np.ndarray  # (DIM, 1) state, filterpy's
    P: np.ndarray  # (DIM, DIM) covariance, filterpy's

    def __init__(self) -> None:
        super().__init__(dim_x=models.DIM, dim_z=2)
        self._dt = 0.0  # [s] step of the running predict
        self.last_d2 = math.nan  # squared Mahalanobis distance of the last gated measurement

    def predict_x(self, u=0) -> None:
        """Nonlinear prediction over the current step (replaces filterpy's linear F x + B u)."""
        self.x = models.motion(self.x, self._dt)

    def predict_step(self, dt: float, Q: np.ndarray) -> None:
        """Advance by ``dt`` [s]: F is the motion Jacobian at the prior state, then filterpy's predict."""
        self._dt = dt
        self.F = models.motion_jacobian(self.x, dt)
        self.Q = Q
        self.predict()

    def gated_update(
        self,
        z: np.ndarray,
        H: np.ndarray,
        hx: np.ndarray,
        R: np.ndarray,
        threshold: float,
        residual: Residual = np.subtract,
    ) -> bool:
        """Apply measurement ``z`` (k x 1) with Jacobian ``H`` and prediction ``hx = h(x)`` if
        y^T S^-1 y <= ``threshold``; return whether it was applied. ``last_d2`` holds the distance.

        The gate is evaluated before filterpy's ``update`` (module doc): a rejected measurement
        leaves x, P and filterpy's records of them as they were, as if it had never arrived."""
        d2 = self.distance(z, H, hx, R, residual)
        self.last_d2 = d2
        if not d2 <= threshold:  # also rejects NaN
            return False
        self.update(z, _constant(H), _constant(hx), R=R, residual=residual)
        self.x[models.THETA, 0] = wrap_angle(self.x[models.THETA, 0])
        return True

    def distance(
        self, z: np.ndarray, H: np.ndarray, hx: np.ndarray, R: np.ndarray, residual: Residual = np.subtract
    ) -> float:
        """d^2 = y^T S^-1 y of measurement ``z`` at the current x, P: y = residual(z, hx) and
        S = H (P H^T) + R, evaluated as filterpy's ``update`` evaluates them."""
        S = np.dot(H, np.dot(self.P, H.T)) + R
        return mahalanobis_squared(residual(z, hx), S)


def _constant(value: np.ndarray) -> Callable[[np.ndarray], np.ndarray]:
    """filterpy calls H and h(x) as functions of x; they were already evaluated at this very x."""
    return lambda _x: value

"""filterpy's ExtendedKalmanFilter with the unicycle prediction and gated updates.

``predict_x`` is overridden with the nonlinear motion of :mod:`models` and ``F`` is set to its
Jacobian at the prior state before each step (filterpy's own ``predict_x`` is linear, ``F x + B u``).
Every update goes through filterpy's ``update`` (Joseph form), with an angle-wrapping residual where
the measurement is an angle; its innovation y and covariance S = H P H^T + R are then tested on the
squared Mahalanobis distance (:mod:`gating`) and a rejected measurement is rolled back.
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

        filterpy's ``update`` computes the innovation y and its covariance S before it applies
        them; the gate reads those (nothing is computed twice) and a rejected measurement is rolled
        back to the prior x and P, as if it had never arrived."""
        x_prior, P_prior = self.x.copy(), self.P.copy()
        self.update(z, _constant(H), _constant(hx), R=R, residual=residual)
        d2 = mahalanobis_squared(self.y, self.S)
        self.last_d2 = d2
        if not d2 <= threshold:  # also rejects NaN
            self.x, self.P = x_prior, P_prior
            self.x_post, self.P_post = x_prior.copy(), P_prior.copy()  # filterpy's record of the posterior
            return False
        self.x[models.THETA, 0] = wrap_angle(self.x[models.THETA, 0])
        return True


def _constant(value: np.ndarray) -> Callable[[np.ndarray], np.ndarray]:
    """filterpy calls H and h(x) as functions of x; they were already evaluated at this very x."""
    return lambda _x: value

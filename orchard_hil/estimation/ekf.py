"""filterpy's ExtendedKalmanFilter with the unicycle prediction and gated updates.

``predict_x`` is overridden with the nonlinear motion of :mod:`models`, and ``F``, kept as one array,
has its seven non-identity entries rewritten with the Jacobian at the prior state before each step
(``models.motion_step``: the motion and its Jacobian from one cos and sin of the midpoint heading;
filterpy's own ``predict_x`` is linear, ``F x + B u``).

Every measurement is gated on the squared Mahalanobis distance (:mod:`gating`) of its innovation
y = z - h(x) (angle-wrapped where it is an angle) with covariance S = H P H^T + R: the y and S of
filterpy's own ``update`` (Joseph form), read after it, so S is evaluated once per measurement, not
once for the gate and again for the update. A rejected measurement is undone by putting the
filter's attributes back as they were: filterpy's update assigns new arrays to x, P, S, K, y and its
records and changes none of the old ones in place, so the references saved before it are the
state before it, and nothing is copied. (A rejection costs an update that is then discarded;
rejections are the rare case, and no tick of ci_short's closed loop has one.)
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter

from orchard_hil.control.angles import wrap as wrap_angle
from orchard_hil.estimation import models
from orchard_hil.estimation.gating import mahalanobis_squared_values

Residual = Callable[[np.ndarray, np.ndarray], np.ndarray]


class UnicycleEKF(ExtendedKalmanFilter):
    """The 6-state filter of :mod:`models` (state layout there). No clock: dt is passed in."""

    x: np.ndarray  # (DIM, 1) state, filterpy's
    P: np.ndarray  # (DIM, DIM) covariance, filterpy's

    def __init__(self) -> None:
        super().__init__(dim_x=models.DIM, dim_z=2)
        # the motion Jacobian: identity but for the seven entries each step rewrites in place
        self.F = np.eye(models.DIM)
        self._moved = (0.0, 0.0, 0.0)  # (x, y, theta) at the end of the running predict
        self.last_d2 = math.nan  # squared Mahalanobis distance of the last gated measurement

    def predict_x(self, u=0) -> None:
        """Nonlinear prediction over the current step (replaces filterpy's linear F x + B u): the
        moving components (Eq. 6, midpoint; ``models.motion``) computed with F in :meth:`predict_step`."""
        x = self.x
        x[models.X, 0], x[models.Y, 0], x[models.THETA, 0] = self._moved

    def predict_step(self, dt: float, Q: np.ndarray) -> None:
        """Advance by ``dt`` [s]: F is the motion Jacobian at the prior state, then filterpy's predict."""
        self._moved = models.motion_step(self.x, dt, self.F)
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

        The gate reads the innovation y and its covariance S = H P H^T + R that filterpy's update
        computed (module doc); a rejected measurement is undone: the filter's attributes are put back
        as they were before the update (their references, saved before it: filterpy's update
        assigns new arrays to x, P and its records and changes none in place, so nothing is copied),
        as if it had never arrived."""
        before = dict(self.__dict__)
        self.R = R  # filterpy's own R (update's R=None): the same R, without its scalar check
        try:
            self.update(z, _constant(H), _constant(hx), residual=residual)
            d2 = mahalanobis_squared_values(
                self.y.ravel().tolist(), self.S.tolist()
            )  # gating.mahalanobis_squared
        except (ValueError, np.linalg.LinAlgError):  # S not finite or singular: filterpy's inverse refuses it
            d2 = math.inf
        if not d2 <= threshold:  # also rejects NaN
            self.__dict__.update(before)
            self.last_d2 = d2
            return False
        self.last_d2 = d2
        x = self.x
        x[models.THETA, 0] = wrap_angle(x.item(models.THETA))
        return True


def _constant(value: np.ndarray) -> Callable[[np.ndarray], np.ndarray]:
    """filterpy calls H and h(x) as functions of x; they were already evaluated at this very x."""
    return lambda _x: value

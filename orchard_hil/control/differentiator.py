"""Linear second-order differentiator for d(theta_d)/dt (docs/CONTROL_LAW.md section 3, Eq. 13).

Continuous form: z1' = z2, z2' = -2 R^2 (z1 - n) - R z2, output psi = z2 ~ n'.
G(s) = 2 R^2 s / (s^2 + R s + 2 R^2): w_n = sqrt(2) R, damping 1 / (2 sqrt(2)), Hurwitz for R > 0.

Discretised with Tustin (bilinear / trapezoidal rule) at the loop's actual period h:

    (I - A h/2) z[k+1] = (I + A h/2) z[k] + B h/2 (n[k] + n[k+1])

which maps the left half plane into the unit disc (stable at every h > 0, unlike forward Euler,
which needs h < 1 / (2 R)), and is exact for the ramp steady state z = (a t - a / (2R), a), so a
ramp's slope is read without bias at the samples (unlike the zero-order-hold form).
The 2x2 solve is written out with scalars: no numpy in the loop.
"""

from __future__ import annotations

import math

from orchard_hil.control.angles import wrap


def continuous_matrices(
    r: float,
) -> tuple[tuple[tuple[float, float], tuple[float, float]], tuple[float, float]]:
    """(A, B) of Eq. (13) for the state (z1, z2) and input n."""
    return ((0.0, 1.0), (-2.0 * r * r, -r)), (0.0, 2.0 * r * r)


def tustin_matrices(
    r: float, h: float
) -> tuple[tuple[tuple[float, float], tuple[float, float]], tuple[float, float]]:
    """(Ad, Bd) with z[k+1] = Ad z[k] + Bd (n[k] + n[k+1]) for the period h [s]."""
    rr = r * r
    det = 1.0 + 0.5 * r * h + 0.5 * rr * h * h
    # M^-1 = [[1 + R h/2, h/2], [-R^2 h, 1]] / det;  N = [[1, h/2], [-R^2 h, 1 - R h/2]]
    m11, m12, m21, m22 = (1.0 + 0.5 * r * h) / det, 0.5 * h / det, -rr * h / det, 1.0 / det
    n11, n12, n21, n22 = 1.0, 0.5 * h, -rr * h, 1.0 - 0.5 * r * h
    ad = ((m11 * n11 + m12 * n21, m11 * n12 + m12 * n22), (m21 * n11 + m22 * n21, m21 * n12 + m22 * n22))
    bd = (m12 * rr * h, m22 * rr * h)
    return ad, bd


class LinearDifferentiator:
    """The Eq. (13) differentiator, Tustin-discretised, fed an unwrapped angle.

    ``bandwidth`` is R [rad/s]. ``init``: ``"zero"`` (z1(0) = z2(0) = 0, the paper) or
    ``"first_input"`` (z1(0) = first input: no start-up transient). With ``angle=True`` the input
    is unwrapped against z1 (n = z1 + wrap(theta_d - z1)) so the 2 pi jumps of a wrapped
    theta_d are never differentiated.
    """

    def __init__(self, bandwidth: float, init: str = "zero", angle: bool = True) -> None:
        if not bandwidth > 0:
            raise ValueError(f"differentiator bandwidth must be > 0, got {bandwidth}")
        if init not in ("zero", "first_input"):
            raise ValueError(f"differentiator init must be 'zero' or 'first_input', got {init!r}")
        self.r = bandwidth
        self.init = init
        self.angle = angle
        self.reset()

    def reset(self) -> None:
        self.z1 = 0.0
        self.z2 = 0.0
        self._n_prev: float | None = None

    def update(self, value: float, dt: float) -> float:
        """Feed the sample taken ``dt`` [s] after the previous one; return psi = z2 ~ dn/dt."""
        n = self.z1 + wrap(value - self.z1) if self.angle else value
        n_prev = self._n_prev
        self._n_prev = n
        if n_prev is None:  # t = 0: the state is its initial value
            if self.init == "first_input":
                self.z1 = n
            return self.z2
        r = self.r
        h = dt
        rr = r * r
        z1, z2 = self.z1, self.z2
        rhs1 = z1 + 0.5 * h * z2
        rhs2 = -rr * h * z1 + (1.0 - 0.5 * r * h) * z2 + rr * h * (n_prev + n)
        det = 1.0 + 0.5 * r * h + 0.5 * rr * h * h
        self.z1 = ((1.0 + 0.5 * r * h) * rhs1 + 0.5 * h * rhs2) / det
        self.z2 = (-rr * h * rhs1 + rhs2) / det
        return self.z2


def natural_frequency(r: float) -> float:
    """w_n = sqrt(2) R [rad/s] of Eq. (13)."""
    return math.sqrt(2.0) * r


DAMPING = 1.0 / (2.0 * math.sqrt(2.0))  #: damping ratio of Eq. (13), independent of R

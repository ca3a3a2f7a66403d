"""Sliding surfaces, one per channel (docs/CONTROL_LAW.md section 5, Eq. 15, 20, 21 and Table 7).

Every surface has the form ``s = c (e - e0) + integral g(e) dt`` and its control law follows from
setting ds/dt = u_r(s) with de/dt = u - ref':

    u = ref' + (u_r(s) - g(e)) / c                                  (Eq. 32-36)

``update(e, dt)`` advances the integral with the loop's actual ``dt`` (trapezoidal rule over the
sampled g) and returns ``(s, g, p)``: the surface value, the surface term and the exponent used.
The first call after ``reset`` records the initial error and returns s with an empty integral.

``hold()`` is the anti-windup of a deployed loop (not in the paper; docs/CONTROL_LAW.md section 7 puts
limits in a separate stage after the law): called after an ``update`` whose command the limits stage
could not pass on, it resets the integral so that s keeps the value it had before that update,
integral := s[k-1] - (e[k] - e0). The surface value stops moving while the actuator cannot follow,
so the integral of g(e) cannot grow for motion that did not happen (conditional integration /
clamping for an integral sliding surface). Without ``hold`` calls nothing changes.
"""

from __future__ import annotations

import math

from orchard_hil.control.exponent import exponent


class _IntegralTermSurface:
    """s = e - e0 + int g(e) dt, the integral advanced trapezoidally with the actual dt.

    Subclasses define ``term(e) -> (g, p)``; ``subtract_initial_error`` selects whether e0 is the
    first error seen (s(0) = 0) or 0.
    """

    gain = 1.0
    subtract_initial_error = False

    def reset(self) -> None:
        self._started = False
        self._e0 = 0.0
        self._integral = 0.0
        self._g_prev = 0.0
        self._e = 0.0  # the error of the last update
        self._s = 0.0  # the surface value the last update returned
        self._s_prev: float | None = None  # the one before it (None: the last update was the first)

    def term(self, e: float) -> tuple[float, float]:
        raise NotImplementedError

    def update(self, e: float, dt: float) -> tuple[float, float, float]:
        g, p = self.term(e)
        if self._started:
            self._integral += 0.5 * dt * (self._g_prev + g)
            self._s_prev = self._s
        else:
            self._started = True
            self._e0 = e if self.subtract_initial_error else 0.0
            self._s_prev = None
        self._g_prev = g
        self._e = e
        self._s = e - self._e0 + self._integral
        return self._s, g, p

    @property
    def value(self) -> float:
        """s after the last update and any hold since."""
        return self._s

    def hold(self) -> float:
        """Keep s at its value before the last update (anti-windup, see the module docstring).

        Returns the held s. After the first update (s(0), nothing to hold) it changes nothing.
        """
        if self._s_prev is not None:
            self._integral = self._s_prev - (self._e - self._e0)
            self._s = self._s_prev
        return self._s


class TvitsmSurface(_IntegralTermSurface):
    """TVITSM, Eq. (15, 20, 21): s = e - e0 + int g, g(e) = k xi |e/xi|^p(e) tanh(e/phi).

    p(e) is the time-varying exponent of Eq. (16); ``subtract_initial_error`` gives s(0) = 0
    (Eq. 15's e0; False drops e0, the x0/y0/theta0 reading of Eq. 20, 21).
    """

    def __init__(
        self,
        k: float,
        xi: float,
        rho: float,
        lam: float,
        eps: float,
        phi: float,
        subtract_initial_error: bool = True,
        plus_branch: bool = False,
    ) -> None:
        self.k, self.xi, self.rho, self.lam, self.eps, self.phi = k, xi, rho, lam, eps, phi
        self.subtract_initial_error = subtract_initial_error
        self.plus_branch = plus_branch
        self.reset()

    def term(self, e: float) -> tuple[float, float]:
        """(g(e), p(e)) of Eq. (15) with the smoothed sign tanh(e / phi)."""
        xi = self.xi
        p = exponent(e, self.rho, self.lam, self.eps, xi, self.plus_branch)
        return self.k * xi * (abs(e) / xi) ** p * math.tanh(e / self.phi), p


class IntegralSurface(_IntegralTermSurface):
    """ISMC / ITSMC of Table 7: s = e + int k xi |e/xi|^p sgn(e) dt with a fixed exponent p.

    p = 1 gives ISMC (g = k e), p = 5/7 ITSMC. The hard sign is what makes them chatter. As
    Table 7 writes them, without the initial error.
    """

    def __init__(self, k: float, xi: float, p: float) -> None:
        self.k, self.xi, self.p = k, xi, p
        self.reset()

    def term(self, e: float) -> tuple[float, float]:
        """(g(e), p) with the hard sign."""
        return self.k * self.xi * (abs(e) / self.xi) ** self.p * ((e > 0.0) - (e < 0.0)), self.p


class LinearSurface:
    """SMC of Table 7: s = k e, no integral and no surface term; the law is u = ref' + u_r(s) / k.

    Also the inner channel with ``inner_integral = false`` (s3 = theta_e, k = 1).
    """

    def __init__(self, k: float) -> None:
        self.gain = k

    def reset(self) -> None:
        pass

    def term(self, e: float) -> tuple[float, float]:
        return 0.0, 1.0

    def update(self, e: float, dt: float) -> tuple[float, float, float]:
        return self.gain * e, 0.0, 1.0

    def hold(self) -> None:
        """Nothing to hold: without an integral s = k e cannot wind up."""


Surface = TvitsmSurface | IntegralSurface | LinearSurface

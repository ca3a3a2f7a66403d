"""Reaching laws u_r(s), the commanded ds/dt (docs/CONTROL_LAW.md section 6, Eq. 23-26).

Each law is a small callable holding one channel's gains. For every law s * u_r(s) < 0 for s != 0
(Theorem 1), so V = s^2 / 2 decreases (Theorem 2). Conditions on the gains (k > 0, 0 < a < 1,
b > 0) are checked by :mod:`orchard_hil.control.config`.
"""

from __future__ import annotations

from dataclasses import dataclass

from orchard_hil.control.switching import sat_sin


@dataclass(frozen=True, slots=True)
class ExponentialReaching:
    """ERL, Eq. (23): u_r = -k11 f(s) - k12 s."""

    k11: float
    k12: float
    boundary: float

    def __call__(self, s: float) -> float:
        return -self.k11 * sat_sin(s, self.boundary) - self.k12 * s


@dataclass(frozen=True, slots=True)
class PowerReaching:
    """PRL, Eq. (24): u_r = -k21 |s|^a21 f(s), 0 < a21 < 1."""

    k21: float
    a21: float
    boundary: float

    def __call__(self, s: float) -> float:
        return -self.k21 * abs(s) ** self.a21 * sat_sin(s, self.boundary)


@dataclass(frozen=True, slots=True)
class DoublePowerReaching:
    """DPRL, Eq. (25): u_r = -k31 |s|^a31 f(s) - k32 |s|^b31 f(s), 0 < a31 < 1, b31 > 0."""

    k31: float
    k32: float
    a31: float
    b31: float
    boundary: float

    def __call__(self, s: float) -> float:
        a = abs(s)
        return -(self.k31 * a**self.a31 + self.k32 * a**self.b31) * sat_sin(s, self.boundary)


@dataclass(frozen=True, slots=True)
class ImprovedDoublePowerReaching:
    """Improved DPRL, Eq. (26): u_r = -k41 f(s) - k42 s - k43 |s|^a41 f(s) - k44 |s|^b41 f(s)."""

    k41: float
    k42: float
    k43: float
    a41: float
    k44: float
    b41: float
    boundary: float

    def __call__(self, s: float) -> float:
        a = abs(s)
        f = sat_sin(s, self.boundary)
        return -(self.k41 + self.k43 * a**self.a41 + self.k44 * a**self.b41) * f - self.k42 * s

    def disturbance_bound(self, m: float) -> float:
        """The steady-state bound on |s| under a matched disturbance |d| <= M, Eq. (45-47).

        |s| <= M / (k42 + k43 |s|^(a41-1) + k44 |s|^(b41-1)) <= M / k42: the extra terms are
        positive, so M / k42 is the bound the paper uses (0.5 / 5 = 0.1 for s3 on the bypass).
        """
        return m / self.k42


ReachingLaw = ExponentialReaching | PowerReaching | DoublePowerReaching | ImprovedDoublePowerReaching

"""Outlier gating: the squared Mahalanobis distance of an innovation against a chi-square quantile.

For an innovation y = z - h(x) with covariance S = H P H^T + R, a consistent filter gives

    d^2 = y^T S^-1 y  ~  chi-square with k = dim(z) degrees of freedom.

The gate accepts when d^2 <= chi2_quantile(confidence, k). Note the *square*: the threshold is a
quantile of d^2, not of d. (robot_localization's ``*_rejection_threshold`` is compared with the
unsquared distance d, so a value taken from a chi-square table there is far too loose; here the
configured number is a confidence level and the quantile is computed for the measurement's k.)
For reference, 0.999 gives 10.83 (k = 1) and 13.82 (k = 2); 0.9999 gives 15.14 and 18.42.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from statistics import NormalDist

import numpy as np


def chi2_quantile(confidence: float, dof: int) -> float:
    """The ``confidence`` quantile of the chi-square distribution with ``dof`` in {1, 2} degrees of freedom.

    Closed forms: k = 1 is the square of a two-sided normal quantile, k = 2 is exponential:
    F(q) = 1 - exp(-q / 2), so q = -2 ln(1 - confidence).
    """
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")
    if dof == 1:
        return NormalDist().inv_cdf(0.5 + confidence / 2.0) ** 2
    if dof == 2:
        return -2.0 * math.log1p(-confidence)
    raise ValueError(f"chi2_quantile supports 1 or 2 degrees of freedom, got {dof}")


def mahalanobis_squared(y: np.ndarray, S: np.ndarray) -> float:
    """d^2 = y^T S^-1 y for a column innovation ``y`` (k x 1) and its covariance ``S`` (k x k).

    By :func:`mahalanobis_squared_values` on the same numbers as Python floats (inf unless S is
    positive definite).
    """
    return mahalanobis_squared_values(y.ravel().tolist(), S.tolist())


def mahalanobis_squared_values(y: Sequence[float], S: Sequence[Sequence[float]]) -> float:
    """d^2 = y^T S^-1 y for k = len(y) >= 1, on Python floats (rows of S as sequences).

    Closed forms for k = 1, 2 and, by Cholesky (S = L L^T, d^2 = |L^-1 y|^2), 3 unrolled and more
    (a GNSS epoch's 4 rows) by the same factorisation in loops: no numpy call for these few numbers.
    A singular or non-positive S gives inf, which every gate rejects.
    """
    k = len(y)
    if k == 1:
        s = S[0][0]
        return y[0] * y[0] / s if s > 0.0 else math.inf
    if k == 2:
        (a, b), (c, d) = S[0], S[1]
        det = a * d - b * c
        if not det > 0.0 or not a > 0.0:
            return math.inf
        y0, y1 = y
        return (d * y0 * y0 - (b + c) * y0 * y1 + a * y1 * y1) / det
    if k == 3:
        return _mahalanobis_squared_3(y, S)
    if k < 1:
        raise ValueError("mahalanobis_squared_values takes at least one row")
    return _mahalanobis_squared_cholesky(y, S)


def _mahalanobis_squared_3(y: Sequence[float], S: Sequence[Sequence[float]]) -> float:
    """k = 3 by the Cholesky factor of the symmetric part of S (inf unless it is positive definite)."""
    (s00, s01, s02), (s10, s11, s12), (s20, s21, s22) = S
    if not s00 > 0.0:
        return math.inf
    l11 = math.sqrt(s00)
    l21 = 0.5 * (s10 + s01) / l11
    l31 = 0.5 * (s20 + s02) / l11
    d22 = s11 - l21 * l21
    if not d22 > 0.0:
        return math.inf
    l22 = math.sqrt(d22)
    l32 = (0.5 * (s21 + s12) - l31 * l21) / l22
    d33 = s22 - l31 * l31 - l32 * l32
    if not d33 > 0.0:
        return math.inf
    l33 = math.sqrt(d33)
    u1 = y[0] / l11
    u2 = (y[1] - l21 * u1) / l22
    u3 = (y[2] - l31 * u1 - l32 * u2) / l33
    return u1 * u1 + u2 * u2 + u3 * u3


def _mahalanobis_squared_cholesky(y: Sequence[float], S: Sequence[Sequence[float]]) -> float:
    """Any k by the Cholesky factor L of the symmetric part of S, forward substitution u = L^-1 y and
    d^2 = |u|^2 (inf unless it is positive definite): :func:`_mahalanobis_squared_3` in loops."""
    k = len(y)
    L: list[list[float]] = []
    u: list[float] = []
    for i in range(k):
        row: list[float] = []
        for j in range(i):
            acc = 0.5 * (S[i][j] + S[j][i])
            for m in range(j):
                acc -= row[m] * L[j][m]
            row.append(acc / L[j][j])
        d = S[i][i] - sum(r * r for r in row)
        if not d > 0.0:
            return math.inf
        row.append(math.sqrt(d))
        L.append(row)
        u.append((y[i] - sum(row[m] * u[m] for m in range(i))) / row[i])
    return sum(v * v for v in u)

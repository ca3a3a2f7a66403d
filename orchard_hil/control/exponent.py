"""The time-varying exponent p(e) of the TVITSM surface (docs/CONTROL_LAW.md section 4, Eq. 16-19).

p is 1 - lam at e = 0, rises smoothly to 1 at |e| = xi and tends to rho far away, so the surface
term |e/xi|^p(e) is steep near the origin and gentle (rho < 1) or aggressive (rho > 1) far out.
"""

from __future__ import annotations

import math


def exponent(e: float, rho: float, lam: float, eps: float, xi: float, plus_branch: bool = False) -> float:
    """p(e), Eq. (16).

    |e| < xi:  1 - lam exp(eps (1 - xi^2 / (xi^2 - e^2)))
    |e| = xi:  1
    |e| > xi:  rho (1 - q) + q,  q = exp(-eps (|e| - xi)^2)

    ``plus_branch`` uses (|e| + xi) in the outer branch, the literal extracted text (the
    ``p_branch = "plus"`` option); it breaks continuity at xi and is kept only for exploration.
    Parameters: rho > 0, 0 < lam < 1, eps > 0, xi > 0 (validated by the controller config).
    """
    a = abs(e)
    if a < xi:
        den = xi * xi - e * e
        if den <= 0.0:  # a rounds to xi
            return 1.0
        return 1.0 - lam * math.exp(eps * (1.0 - xi * xi / den))
    if a == xi:
        return 1.0
    d = a + xi if plus_branch else a - xi
    q = math.exp(-eps * d * d)
    return rho * (1.0 - q) + q

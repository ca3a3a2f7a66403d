"""p(e) of Eq. (16): its value at 0, continuity at xi, its limit, a bounded slope."""

from __future__ import annotations

import math
from typing import TypedDict

from hypothesis import given
from hypothesis import strategies as st

from orchard_hil.control.exponent import exponent


class Shape(TypedDict):
    """The exponent's parameters (Eq. 16)."""

    rho: float
    lam: float
    eps: float
    xi: float


OUTER = Shape(rho=0.6, lam=0.4, eps=0.1, xi=1.6)
INNER = Shape(rho=1.5, lam=0.4, eps=2.0, xi=math.pi / 36)
params = st.fixed_dictionaries(
    dict(
        rho=st.floats(0.05, 5.0),
        lam=st.floats(0.01, 0.99),
        eps=st.floats(0.01, 10.0),
        xi=st.floats(0.01, 5.0),
    )
)


def test_origin_value_is_one_minus_lambda():
    for p in (OUTER, INNER):
        assert exponent(0.0, **p) == 1.0 - p["lam"]


@given(params)
def test_continuous_at_xi_from_both_sides(p):
    xi = p["xi"]
    assert exponent(xi, **p) == 1.0
    for side in (-1.0, 1.0):
        assert abs(exponent(side * xi * (1 - 1e-7), **p) - 1.0) < 1e-6
        assert abs(exponent(side * xi * (1 + 1e-7), **p) - 1.0) < 1e-6


@given(params, st.floats(-20, 20))
def test_even_and_between_its_extremes(p, e):
    v = exponent(e, **p)
    assert v == exponent(-e, **p)
    lo = min(1.0 - p["lam"], p["rho"], 1.0)
    hi = max(1.0, p["rho"])
    assert lo - 1e-12 <= v <= hi + 1e-12


def test_tends_to_rho_far_away():
    for p in (OUTER, INNER):
        assert abs(exponent(1e3, **p) - p["rho"]) < 1e-9
    assert exponent(20.0, **OUTER) < exponent(5.0, **OUTER) < 1.0  # outer: falls towards rho < 1
    assert exponent(1.0, **INNER) > exponent(0.1, **INNER) > 1.0  # inner: rises towards rho > 1


def test_slope_bounded_everywhere_with_the_minus_branch():
    for p in (OUTER, INNER):
        xi = p["xi"]
        h = xi * 1e-6
        grid = [xi * (i / 4000.0) for i in range(-16000, 16001)]
        slope = max(abs(exponent(e + h, **p) - exponent(e - h, **p)) / (2 * h) for e in grid)
        assert slope < 5.0 / xi


def test_plus_branch_is_the_literal_text_and_jumps_at_xi():
    p = OUTER
    outside = exponent(p["xi"] * (1 + 1e-9), **p, plus_branch=True)
    assert abs(outside - 0.74) < 0.01  # docs/CONTROL_LAW.md: p(xi+) = 0.74 with the outer parameters

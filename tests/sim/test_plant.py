"""The RK4 unicycle (Eq. 6) and the Eq. (12) heading disturbance."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from orchard_hil.sim.plant import SineDisturbance, rk4_unicycle


@given(st.floats(-2, 2), st.floats(-3, 3).filter(lambda w: abs(w) > 1e-3), st.floats(-math.pi, math.pi))
def test_rk4_matches_the_exact_arc(v, w, theta0):
    x = y = 0.0
    th = theta0
    h, n = 1e-3, 1000  # 1 s in 1 ms steps
    for k in range(n):
        x, y, th = rk4_unicycle(x, y, th, v, w, k * h, h)
    t = n * h
    ex = v / w * (math.sin(theta0 + w * t) - math.sin(theta0))
    ey = -v / w * (math.cos(theta0 + w * t) - math.cos(theta0))
    assert (x, y, th) == pytest.approx((ex, ey, theta0 + w * t), abs=1e-9)


def test_disturbance_is_the_papers_window():
    d = SineDisturbance(0.5, 1.0, 35.0, 45.0)
    assert d(34.99) == 0.0 and d(45.01) == 0.0
    assert d(35.25) == pytest.approx(0.5) and d(35.75) == pytest.approx(-0.5)
    assert max(abs(d(35 + k * 1e-3)) for k in range(10_001)) <= 0.5


def test_disturbance_enters_the_heading_only():
    d = SineDisturbance(0.5, 1.0, 0.0, 10.0)
    x, y, th = 0.0, 0.0, 0.0
    for k in range(250):  # quarter period: int 0.5 sin(2 pi t) dt = 0.5 / (2 pi)
        x, y, th = rk4_unicycle(x, y, th, 0.0, 0.0, k * 1e-3, 1e-3, d)
    assert (x, y) == (0.0, 0.0)
    assert th == pytest.approx(0.5 / (2 * math.pi) * (1 - math.cos(math.pi / 2)), abs=1e-9)

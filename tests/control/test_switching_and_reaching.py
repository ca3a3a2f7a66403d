"""f(s) of Eq. (22) and the reaching laws of Eq. (23-26): oddness, continuity, s u_r(s) < 0."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from orchard_hil.control.config import ControllerConfig, ReachingKind
from orchard_hil.control.factory import make_reaching_law
from orchard_hil.control.reaching import ImprovedDoublePowerReaching
from orchard_hil.control.switching import sat_sin

B = 0.1
magnitudes = st.floats(1e-9, 1e6)


@given(st.floats(-1e6, 1e6))
def test_switching_is_odd_and_bounded(s):
    assert sat_sin(-s, B) == -sat_sin(s, B)
    assert abs(sat_sin(s, B)) <= 1.0


def test_switching_continuous_at_the_boundary_layer():
    for edge in (B, -B):
        inside = sat_sin(edge * (1 - 1e-9), B)
        assert abs(inside - sat_sin(edge, B)) < 1e-8
    assert sat_sin(0.5 * B, B) == pytest.approx(math.sin(math.pi / 4))


LAWS = [(law, ch) for law in ReachingKind for ch in range(3)]


@pytest.mark.parametrize("law,channel", LAWS, ids=[f"{law.value}-{c}" for law, c in LAWS])
@given(magnitudes, st.booleans())
def test_every_law_points_towards_the_surface(law, channel, magnitude, negative):
    u_r = make_reaching_law(ControllerConfig(reaching_law=law), channel)
    s = -magnitude if negative else magnitude
    assert s * u_r(s) < 0  # Theorem 1
    assert u_r(-s) == -u_r(s)


@pytest.mark.parametrize("law", list(ReachingKind), ids=lambda law: law.value)
def test_lyapunov_function_decreases_along_the_reaching_phase(law):
    u_r = make_reaching_law(ControllerConfig(reaching_law=law), 2)
    for s0 in (2.0, 0.3, -0.05):
        s, dt = s0, 1e-4  # [s]
        values = [s * s / 2]
        for _ in range(20_000):
            s += dt * u_r(s)
            values.append(s * s / 2)
        assert all(b <= a for a, b in zip(values, values[1:]))  # Theorem 2
        assert abs(s) < 0.5 * abs(s0)


def test_disturbance_bound_is_m_over_k42():
    law = make_reaching_law(ControllerConfig(), 2)
    assert isinstance(law, ImprovedDoublePowerReaching)
    assert law.disturbance_bound(0.5) == pytest.approx(0.1)

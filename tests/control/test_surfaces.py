"""Sliding surfaces (Eq. 15, 20, 21, Table 7): s(0) = 0, the integral, and the laws they imply."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from orchard_hil.control.config import ControllerConfig, SurfaceKind
from orchard_hil.control.factory import make_surface
from orchard_hil.control.surfaces import IntegralSurface, LinearSurface, TvitsmSurface


def tvitsm(**kw) -> TvitsmSurface:
    args = dict(k=3.0, xi=1.6, rho=0.6, lam=0.4, eps=0.1, phi=0.1)
    return TvitsmSurface(**(args | kw))


@given(st.floats(-10, 10))
def test_tvitsm_starts_on_the_surface(e0):
    s, g, p = tvitsm().update(e0, 0.01)
    assert s == 0.0
    assert g == pytest.approx(3.0 * 1.6 * (abs(e0) / 1.6) ** p * math.tanh(e0 / 0.1))


@given(st.floats(-10, 10))
def test_surface_term_is_odd_and_opposes_nothing_at_zero(e):
    surface = tvitsm()
    assert surface.term(-e)[0] == -surface.term(e)[0]
    assert surface.term(0.0)[0] == 0.0


def test_integral_advances_with_the_actual_dt_trapezoidally():
    surface = tvitsm(subtract_initial_error=False)
    e = 0.5
    g = surface.term(e)[0]
    surface.update(e, 0.0)
    s_a, _, _ = surface.update(e, 0.02)
    s_b, _, _ = surface.update(e, 0.03)
    assert s_a == pytest.approx(e + 0.02 * g)
    assert s_b == pytest.approx(e + 0.05 * g)


def test_reset_forgets_the_initial_error_and_integral():
    surface = tvitsm()
    surface.update(1.0, 0.01)
    surface.update(0.8, 0.01)
    surface.reset()
    assert surface.update(-0.3, 0.01)[0] == 0.0


def test_on_the_surface_the_error_decays():
    """With s' = 0 the error obeys e' = -g(e): it converges (asymptotically, docs/CONTROL_LAW.md
    section 5)."""
    surface = tvitsm(k=3.0, xi=math.pi / 36, rho=1.5, eps=2.0)
    e, dt = 0.5, 1e-3  # [rad], [s]
    trace = []
    for _ in range(20_000):
        e -= dt * surface.term(e)[0]
        trace.append(e)
    assert all(0 < b < a for a, b in zip(trace, trace[1:]))  # monotone, never crosses zero
    assert trace[4999] < 0.01  # 5 s
    assert trace[-1] < 0.5 * trace[9999]  # still converging at 20 s: asymptotic, not finite-time


def test_comparison_surfaces_of_table_7():
    cfg = ControllerConfig()
    smc = make_surface(ControllerConfig(surface=SurfaceKind.SMC), 0)
    assert isinstance(smc, LinearSurface) and smc.update(0.2, 0.01)[0] == pytest.approx(3.0 * 0.2)
    ismc = make_surface(ControllerConfig(surface=SurfaceKind.ISMC), 0)
    assert isinstance(ismc, IntegralSurface) and ismc.term(0.4)[0] == pytest.approx(3.0 * 0.4)
    itsmc = make_surface(ControllerConfig(surface=SurfaceKind.ITSMC), 1)
    assert itsmc.term(-0.4)[0] == pytest.approx(-3.0 * 1.6 * (0.4 / 1.6) ** (5 / 7))
    assert itsmc.term(1e-9)[0] > 0 and itsmc.term(-1e-9)[0] < 0  # hard sign: no smoothing
    assert isinstance(make_surface(cfg, 2), TvitsmSurface)


def test_inner_integral_false_makes_s3_the_heading_error():
    surface = make_surface(ControllerConfig(inner_integral=False), 2)
    assert surface.update(0.3, 0.01) == (0.3, 0.0, 1.0)
    assert isinstance(make_surface(ControllerConfig(inner_integral=False), 0), TvitsmSurface)


def test_smc_gain_defaults_to_the_channel_gain_and_can_be_set():
    assert make_surface(ControllerConfig(surface=SurfaceKind.SMC), 2).gain == 3.0
    assert make_surface(ControllerConfig(surface=SurfaceKind.SMC, smc_gain=(1.0, 1.0, 1.0)), 2).gain == 1.0

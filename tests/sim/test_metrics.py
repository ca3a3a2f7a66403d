"""orchard_hil.metrics: the section 10 indices on signals with known answers."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from orchard_hil.metrics import (
    iae,
    ise,
    itae,
    project_onto_path,
    settling_time,
    tracking_metrics,
    variation_rate,
)

T = np.linspace(0.0, 10.0, 10_001)


def test_integrals_of_a_decaying_exponential():
    e = np.exp(-T)
    assert iae(T, e) == pytest.approx(1.0 - math.exp(-10), rel=1e-6)
    assert ise(T, e) == pytest.approx(0.5 * (1.0 - math.exp(-20)), rel=1e-6)
    assert itae(T, -e) == pytest.approx(1.0 - 11 * math.exp(-10), rel=1e-6)


def test_settling_time_is_the_last_exit_from_the_band():
    e = np.exp(-T)
    assert settling_time(T, e, 0.01) == pytest.approx(math.log(100), abs=1e-3)
    assert settling_time(T, np.zeros_like(T), 0.01) == 0.0
    bump = e.copy()
    bump[8000] = 0.02  # leaves the band once at t = 8 s
    assert settling_time(T, bump, 0.01) == pytest.approx(8.001)
    assert settling_time(T, np.sin(T), 0.01) is None


@given(st.floats(0.1, 10), st.integers(1, 20))
def test_variation_rate_of_a_square_wave(amplitude, flips):
    t = np.linspace(0.0, 10.0, 20_000, endpoint=False)
    x = amplitude * np.where(np.floor(flips * t / 10.0) % 2 == 0, 1.0, -1.0)  # flips - 1 jumps of 2 A
    assert variation_rate(t, x) == pytest.approx(2 * amplitude * (flips - 1) / t[-1], rel=1e-9, abs=1e-9)


@given(st.floats(-0.5, 0.5), st.floats(0.0, 0.5))
def test_projection_onto_an_arc(offset, fraction):
    a = np.linspace(0.0, math.pi, 400)  # CCW semicircle of radius 2 around the origin
    path = np.column_stack((2 * np.cos(a), 2 * np.sin(a)))
    phi = fraction * math.pi
    r = 2.0 - offset  # offset > 0: inside the circle, i.e. left of a CCW path
    along, cross = project_onto_path(path, np.array([[r * math.cos(phi), r * math.sin(phi)]]))
    assert cross[0] == pytest.approx(offset, abs=2e-4)
    assert along[0] == pytest.approx(2 * phi, abs=2e-3)


def test_tracking_metrics_sum_position_channels():
    x_e, y_e = np.exp(-T), -2 * np.exp(-T)
    zeros = np.zeros_like(T)
    m = tracking_metrics(T, x_e, y_e, zeros, zeros, zeros, zeros, np.ones_like(T), np.sin(T))
    assert m.iae_position == pytest.approx(3 * (1 - math.exp(-10)), rel=1e-6)
    assert m.ise_position == pytest.approx(5 * 0.5 * (1 - math.exp(-20)), rel=1e-6)
    assert m.settling_x == pytest.approx(math.log(100), abs=1e-3)
    assert m.settling_y == pytest.approx(math.log(200), abs=1e-3)
    assert m.peak_v == 1.0 and m.chatter_v == 0.0 and m.cross_track_rms is None
    assert m.peak_s3_after is None  # no transient given
    plain = tracking_metrics(
        T, x_e, y_e, zeros, zeros, zeros, zeros, zeros, zeros, surfaces=False, transient=1.0
    )
    assert plain.settling_s1 is None and plain.peak_s3_after is None


def test_peak_of_the_surfaces_after_the_transient():
    s3 = np.where(T < 2.0, 1.0, 0.05 * np.sin(T))
    zeros = np.zeros_like(T)
    m = tracking_metrics(T, zeros, zeros, zeros, zeros, 2 * zeros, s3, zeros, zeros, transient=2.0)
    assert m.peak_s3_after == pytest.approx(0.05, rel=1e-6) and m.peak_s1_after == 0.0


def test_heading_to_path_is_the_heading_against_the_tangent_at_the_foot_point():
    """An L-shaped path (east, then north): a pose beside the first leg is scored against east, one
    beside the second against north, wrapped to [-pi, pi)."""
    from orchard_hil.metrics import heading_to_path

    leg = np.linspace(0.0, 10.0, 201)
    path = np.vstack(
        [np.column_stack([leg, np.zeros_like(leg)]), np.column_stack([np.full(200, 10.0), leg[1:]])]
    )
    xy = np.array([[3.0, 0.2], [10.3, 6.0], [5.0, -0.1]])
    theta = np.array([0.1, np.pi / 2 - 0.2, np.pi])
    err = heading_to_path(path, xy, theta)
    assert err == pytest.approx([0.1, -0.2, -np.pi], abs=1e-9)

"""The motion and measurement models: Jacobians against finite differences, wrapping, exactness."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from orchard_hil.control.angles import wrap as wrap_angle
from orchard_hil.estimation import models
from orchard_hil.estimation.config import ProcessNoiseConfig
from orchard_hil.estimation.models import BIAS, THETA, V, W, X, Y

finite = st.floats(-50.0, 50.0, allow_nan=False)
angles = st.floats(-math.pi, math.pi)
speeds = st.floats(-2.0, 2.0)
rates = st.floats(-3.0, 3.0)
steps = st.floats(1e-3, 0.2)


def state(x=0.0, y=0.0, theta=0.0, v=0.0, w=0.0, b=0.0) -> np.ndarray:
    return np.array([[x], [y], [theta], [v], [w], [b]], dtype=float)


def numeric_jacobian(f, x: np.ndarray, eps: float = 1e-6, angle_rows: tuple[int, ...] = ()) -> np.ndarray:
    """Central differences, wrapping the output rows that are angles."""
    fx = f(x)
    J = np.zeros((fx.shape[0], x.shape[0]))
    for j in range(x.shape[0]):
        dx = np.zeros_like(x)
        dx[j, 0] = eps
        diff = f(x + dx) - f(x - dx)
        for r in angle_rows:
            diff[r, 0] = wrap_angle(diff[r, 0])
        J[:, j] = diff[:, 0] / (2 * eps)
    return J


@settings(max_examples=200)
@given(finite, finite, angles, speeds, rates, st.floats(-0.05, 0.05), steps)
def test_motion_jacobian_matches_finite_differences(x, y, theta, v, w, b, dt):
    s = state(x, y, theta, v, w, b)
    F = models.motion_jacobian(s, dt)
    J = numeric_jacobian(lambda z: models.motion(z, dt), s, angle_rows=(THETA,))
    np.testing.assert_allclose(F, J, atol=1e-7)


@settings(max_examples=200)
@given(finite, finite, angles, st.floats(-1.0, 1.0), st.floats(-1.0, 1.0))
def test_gnss_jacobian_matches_finite_differences(x, y, theta, forward, left):
    s = state(x, y, theta, 1.0, 0.2, 0.0)
    H = models.gnss_position_jacobian(s, forward, left)
    J = numeric_jacobian(lambda z: models.gnss_position_h(z, forward, left), s)
    np.testing.assert_allclose(H, J, atol=1e-7)


@pytest.mark.parametrize(
    "h, H, angle_rows",
    [
        (models.odometry_h, models.ODOMETRY_H, ()),
        (models.gyro_h, models.GYRO_H, ()),
        (models.heading_h, models.HEADING_H, (0,)),
        (models.course_h, models.HEADING_H, (0,)),
    ],
)
@pytest.mark.parametrize("theta, v", [(0.3, 1.0), (-2.9, -0.7), (3.1, 0.4)])
def test_linear_measurement_jacobians(h, H, angle_rows, theta, v):
    s = state(1.0, 2.0, theta, v, 0.3, 0.01)
    np.testing.assert_allclose(H, numeric_jacobian(h, s, angle_rows=angle_rows), atol=1e-7)


@given(st.floats(-1e4, 1e4))
def test_wrap_angle_range_and_identity(a):
    w = wrap_angle(a)
    assert -math.pi < w <= math.pi
    assert math.isclose(math.cos(w), math.cos(a), abs_tol=1e-9) and math.isclose(
        math.sin(w), math.sin(a), abs_tol=1e-9
    )


def test_wrap_angle_at_pi():
    assert wrap_angle(math.pi) == math.pi
    assert wrap_angle(-math.pi) == math.pi
    assert wrap_angle(3 * math.pi) == math.pi


def test_motion_wraps_heading_through_pi():
    s = state(theta=math.pi - 0.01, v=1.0, w=2.0)
    out = models.motion(s, 0.01)
    assert math.isclose(out[THETA, 0], -math.pi + 0.01, abs_tol=1e-12)


@given(speeds, rates, angles)
def test_motion_on_an_arc_stays_on_the_circle(v, w, theta0):
    """Many midpoint steps on a constant-rate arc end near the exact arc end point (Eq. 6)."""
    dt, n = 0.01, 100
    s = state(theta=theta0, v=v, w=w)
    for _ in range(n):
        s = models.motion(s, dt)
    T = n * dt
    # the exact arc end point as its chord: length v T sin(h)/h along theta0 + h, h = w T / 2
    # (v/w (sin(theta0 + wT) - sin theta0) is the same point but cancels catastrophically for small w)
    h = 0.5 * w * T
    chord = v * T * (math.sin(h) / h if h != 0.0 else 1.0)
    ex, ey = chord * math.cos(theta0 + h), chord * math.sin(theta0 + h)
    # midpoint rule: the chord of each step is shorter than the arc by (w dt)^2 / 24
    assert math.hypot(s[X, 0] - ex, s[Y, 0] - ey) <= abs(v) * T * (w * dt) ** 2 / 20 + 1e-9
    assert s[V, 0] == v and s[W, 0] == w and s[BIAS, 0] == 0.0


def test_wheels_to_body_is_eq1():
    assert models.wheels_to_body(0.9, 1.1, 0.5) == pytest.approx((1.0, 0.4))


def test_process_noise_scales_with_dt():
    q = ProcessNoiseConfig()
    np.testing.assert_allclose(models.process_noise(0.02, q), 2 * models.process_noise(0.01, q))
    assert np.all(np.diag(models.process_noise(0.01, q)) >= 0)


def test_angle_residual_wraps():
    r = models.angle_residual(np.array([[-math.pi + 0.01]]), np.array([[math.pi - 0.01]]))
    assert r[0, 0] == pytest.approx(0.02)


def test_course_reverses_with_v():
    assert models.course_h(state(theta=0.5, v=-1.0))[0, 0] == pytest.approx(0.5 - math.pi)
    assert models.course_h(state(theta=0.5, v=1.0))[0, 0] == pytest.approx(0.5)

"""Host command limits: bounds always hold, curvature is kept whenever it can be."""

from __future__ import annotations

import math

from hypothesis import given
from hypothesis import strategies as st

from orchard_hil.run.limits import LimitsConfig, limit_command

CFG = LimitsConfig(v_max=1.0, w_max=1.5, a_max=2.0, alpha_max=4.0)
speeds = st.floats(-5, 5, allow_nan=False)


@given(speeds, speeds, st.floats(-1, 1), st.floats(-1.5, 1.5), st.floats(0.001, 0.05))
def test_bounds_always_hold(v, w, v_prev, w_prev, dt):
    out = limit_command(v, w, v_prev, w_prev, dt, CFG)
    assert abs(out.v) <= CFG.v_max + 1e-9 and abs(out.w) <= CFG.w_max + 1e-9
    assert abs(out.v - v_prev) <= CFG.a_max * dt + 1e-9
    assert abs(out.w - w_prev) <= CFG.alpha_max * dt + 1e-9


@given(speeds, speeds, st.floats(-1, 1), st.floats(-1.5, 1.5), st.floats(0.001, 0.05))
def test_curvature_kept_when_reported(v, w, v_prev, w_prev, dt):
    out = limit_command(v, w, v_prev, w_prev, dt, CFG)
    if out.curvature_kept and not (v == 0 and w == 0):
        # (out.v, out.w) is a non-negative multiple of (v, w): the cross product vanishes, same direction
        assert abs(out.v * w - out.w * v) <= 1e-9 * max(1.0, abs(v), abs(w))
        assert out.v * v >= -1e-12 and out.w * w >= -1e-12


def test_velocity_scaling_keeps_the_arc():
    out = limit_command(3.0, 1.5, 3.0 * 1 / 3, 0.5, 1.0, CFG)  # generous dt: velocity limit only
    assert out.velocity_limited and out.curvature_kept
    assert math.isclose(out.v, 1.0) and math.isclose(out.w, 0.5)


def test_ramp_to_zero_along_the_arc():
    v, w, steps = 1.0, 1.0, 0
    while (v, w) != (0.0, 0.0) and steps < 1000:
        out = limit_command(0.0, 0.0, v, w, 0.01, CFG)
        assert math.isclose(out.w * 1.0, out.v * 1.0, abs_tol=1e-12)  # kappa = 1 kept while ramping
        v, w, steps = out.v, out.w, steps + 1
    # a_max = 2 m/s^2 from 1 m/s binds (alpha_max would allow 0.25 s): 0.5 s = 50 ticks at 100 Hz
    assert 49 <= steps <= 51


def test_inside_limits_untouched():
    out = limit_command(0.5, 0.2, 0.49, 0.21, 0.01, CFG)
    assert (out.v, out.w) == (0.5, 0.2) and not out.velocity_limited and not out.accel_limited


@given(speeds, speeds)
def test_wheel_speed_limit_keeps_both_sides_within_the_motors(v, w):
    cfg = LimitsConfig(v_max=1.2, w_max=2.0, a_max=1e3, alpha_max=1e3, wheel_speed_max=1.6, track_width=0.6)
    out = limit_command(v, w, 0.0, 0.0, 1.0, cfg)
    v_left, v_right = out.v - out.w * 0.3, out.v + out.w * 0.3  # Eq. (1)
    assert max(abs(v_left), abs(v_right)) <= 1.6 + 1e-9
    assert abs(out.v * w - out.w * v) <= 1e-9 * max(1.0, abs(v), abs(w))

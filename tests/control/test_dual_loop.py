"""The dual-loop law (Eq. 8-12, 32-36) step by step, and the pure pursuit baseline."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from orchard_hil.control import ControllerConfig, Pose, make_controller
from orchard_hil.trajectory.base import ReferenceSample, sample_from_motion

names = st.sampled_from(
    [
        "ERL-TVITSMC",
        "PRL-TVITSMC",
        "DPRL-TVITSMC",
        "Improved DPRL-TVITSMC",
        "Improved DPRL-SMC",
        "Improved DPRL-ISMC",
        "Improved DPRL-ITSMC",
    ]
)
coords = st.floats(-50, 50)


def ref_at(x: float, y: float, vx: float, vy: float) -> ReferenceSample:
    return sample_from_motion(x, y, vx, vy, 0.0, 0.0)


@settings(max_examples=60)
@given(names, coords, coords, st.floats(-10, 10), coords, coords, st.floats(-2, 2), st.floats(-2, 2))
def test_on_the_reference_the_command_is_the_feedforward(name, x, y, th, rx, ry, vx, vy):
    ctrl = make_controller(ControllerConfig().named(name))
    ref = ref_at(x, y, vx, vy)
    out = ctrl.step(Pose(x, y, ref.theta), ref, 0.01)
    d = out.diagnostics
    assert (d.x_e, d.y_e, d.s1, d.s2) == (0.0, 0.0, 0.0, 0.0)
    assert out.v == pytest.approx(math.hypot(vx, vy))
    if math.hypot(vx, vy) > 1e-6:
        assert d.theta_d == pytest.approx(ref.theta)


@settings(max_examples=60)
@given(names, coords, coords, st.floats(-10, 10), coords, coords, st.floats(-2, 2), st.floats(-2, 2))
def test_outputs_are_finite_and_the_heading_error_wrapped(name, x, y, th, rx, ry, vx, vy):
    ctrl = make_controller(ControllerConfig().named(name))
    for k in range(3):
        out = ctrl.step(Pose(x + 0.01 * k, y, math.remainder(th, 2 * math.pi)), ref_at(rx, ry, vx, vy), 0.01)
        assert math.isfinite(out.v) and math.isfinite(out.w)
        assert -math.pi < out.diagnostics.theta_e <= math.pi
        assert out.v >= 0.0


def test_position_error_pulls_the_virtual_velocity_back():
    ctrl = make_controller(ControllerConfig())
    ref = ref_at(0.0, 0.0, 1.0, 0.0)
    ctrl.step(Pose(-0.5, 0.3, 0.0), ref, 0.01)
    out = ctrl.step(Pose(-0.5, 0.3, 0.0), ref, 0.01)
    d = out.diagnostics
    assert d.u1 > 1.0 and d.u2 < 0.0  # behind and to the left: speed up, steer right
    assert d.theta_d < 0.0


def test_the_same_inputs_give_the_same_numbers_after_reset():
    ctrl = make_controller(ControllerConfig())
    poses = [Pose(0.1 * k, 0.05 * k * k, 0.02 * k) for k in range(50)]
    refs = [ref_at(0.12 * k, 0.0, 1.2, 0.3) for k in range(50)]
    first = [ctrl.step(p, r, 0.01) for p, r in zip(poses, refs)]
    ctrl.reset()
    second = [ctrl.step(p, r, 0.01) for p, r in zip(poses, refs)]
    assert first == second


def test_first_input_init_removes_the_start_up_kick():
    ref = ref_at(1.0, 1.0, 1.0, 1.0)
    zero = make_controller(ControllerConfig())
    first = make_controller(ControllerConfig(differentiator_init="first_input"))
    for ctrl in (zero, first):
        ctrl.step(Pose(0.0, 0.0, 0.0), ref, 0.01)
    kick_zero = zero.step(Pose(0.0, 0.0, 0.0), ref, 0.01).diagnostics.dtheta_d
    kick_first = first.step(Pose(0.0, 0.0, 0.0), ref, 0.01).diagnostics.dtheta_d
    assert abs(kick_first) < 0.1 * abs(kick_zero)


# --- pure pursuit -----------------------------------------------------------------------------


def pp(path: np.ndarray):
    return make_controller(ControllerConfig(kind="pure_pursuit"), path)


LINE = np.column_stack((np.linspace(0, 20, 401), np.zeros(401)))


def test_pure_pursuit_steers_towards_the_path():
    ctrl = pp(LINE)
    ref = ref_at(2.0, 0.0, 1.0, 0.0)
    left = ctrl.step(Pose(2.0, 0.2, 0.0), ref, 0.01)
    assert left.v == pytest.approx(1.0) and left.w < 0
    ctrl.reset()
    right = ctrl.step(Pose(2.0, -0.2, 0.0), ref, 0.01)
    assert right.w == pytest.approx(-left.w)


def test_pure_pursuit_rotates_in_place_when_facing_away():
    out = pp(LINE).step(Pose(2.0, 0.0, math.pi), ref_at(2.0, 0.0, 1.0, 0.0), 0.01)
    assert out.v == 0.0 and abs(out.w) == pytest.approx(1.8)


def test_pure_pursuit_regulates_speed_on_tight_curves():
    a = np.linspace(0.0, math.pi, 200)
    r = 0.6  # [m] < regulated_min_radius 0.9 m
    circle = np.column_stack((r * np.sin(a), r - r * np.cos(a)))
    ctrl = pp(np.vstack((circle, circle[-1] + np.column_stack((-np.linspace(0.01, 5, 100), np.zeros(100))))))
    out = ctrl.step(Pose(0.0, 0.0, 0.0), ref_at(0.0, 0.0, 0.5, 0.0), 0.01)  # lookahead 0.75 m
    assert out.v == pytest.approx(0.5 * r / 0.9, rel=0.02)  # scaled by radius / min radius
    assert out.w == pytest.approx(out.v / r, rel=0.02)


def test_pure_pursuit_stops_at_the_end():
    out = pp(LINE).step(Pose(20.0, 0.0, 0.0), ref_at(20.0, 0.0, 1.0, 0.0), 0.01)
    assert out.v == 0.0


def test_pure_pursuit_schedule_gain_catches_up_with_the_reference():
    from dataclasses import replace

    cfg = ControllerConfig(kind="pure_pursuit")
    behind = Pose(2.0, 0.0, 0.0)
    ref = ref_at(5.0, 0.0, 1.0, 0.0)  # 3 m ahead along the path
    plain = make_controller(cfg, LINE).step(behind, ref, 0.01)
    assert plain.v == pytest.approx(1.0)  # Nav2 behaviour: the reference speed only
    gain = replace(cfg, pure_pursuit=replace(cfg.pure_pursuit, schedule_gain=0.5))
    catching = make_controller(gain, LINE).step(behind, ref, 0.01)
    assert catching.v == pytest.approx(1.0 + 0.5 * 3.0, rel=0.02)


@pytest.mark.parametrize("name", ["Improved DPRL-TVITSMC", "Improved DPRL-ITSMC", "Pure pursuit (RPP)"])
@pytest.mark.parametrize(
    "bad", [Pose(float("nan"), 0.0, 0.0), Pose(0.0, float("inf"), 0.0), Pose(0.0, 0.0, float("nan"))]
)
def test_a_non_finite_pose_gives_a_non_finite_command_and_leaves_the_state_alone(name, bad):
    cfg = ControllerConfig().named(name)
    clean, hit = make_controller(cfg, LINE), make_controller(cfg, LINE)
    poses = [Pose(0.1 * k, 0.2, 0.05) for k in range(5)]
    refs = [ref_at(0.1 * k + 0.5, 0.0, 1.0, 0.0) for k in range(5)]
    for p, r in zip(poses[:3], refs[:3]):
        assert clean.step(p, r, 0.01) == hit.step(p, r, 0.01)
    rejected = hit.step(bad, refs[3], 0.01)
    assert not math.isfinite(rejected.v) and not math.isfinite(rejected.w)
    assert clean.step(poses[3], refs[3], 0.01) == hit.step(poses[3], refs[3], 0.01)
    assert math.isnan(hit.step(poses[4], refs[4], float("nan")).w)

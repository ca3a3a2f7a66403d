"""Anti-windup: surfaces hold while the limits stage cuts the command; nothing changes without limits."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from orchard_hil.control import ControllerConfig, Pose, make_controller
from orchard_hil.control.dual_loop import DualLoopController
from orchard_hil.control.surfaces import IntegralSurface, TvitsmSurface
from orchard_hil.run.limits import LimitsConfig, limit_command
from orchard_hil.sim.plant import rk4_unicycle
from orchard_hil.trajectory.base import sample_from_motion

errors = st.lists(st.floats(-5, 5), min_size=2, max_size=20)


@given(errors, st.floats(1e-3, 0.1))
def test_hold_keeps_the_surface_value_of_the_previous_update(es, dt):
    surface = TvitsmSurface(3.0, 1.6, 0.6, 0.4, 0.1, 0.1)
    s_prev, _, _ = surface.update(es[0], dt)
    for e in es[1:]:
        surface.update(e, dt)
        assert surface.hold() == pytest.approx(s_prev, abs=1e-12)
    # after the holds, s moves on from the held value by the next trapezoid only
    g_last = surface.term(es[-1])[0]
    s_next, g, _ = surface.update(es[-1], dt)
    assert s_next == pytest.approx(s_prev + 0.5 * dt * (g_last + g), abs=1e-9)


def test_hold_after_the_first_update_changes_nothing():
    for surface in (
        TvitsmSurface(3.0, 1.6, 0.6, 0.4, 0.1, 0.1, subtract_initial_error=False),
        IntegralSurface(3.0, 1.6, 5.0 / 7.0),
    ):
        s0, _, _ = surface.update(0.7, 0.01)
        assert surface.hold() == s0


paths = st.lists(st.tuples(st.floats(-3, 3), st.floats(-3, 3), st.floats(-3, 3)), min_size=3, max_size=30)
names = st.sampled_from(["Improved DPRL-TVITSMC", "ERL-TVITSMC", "Improved DPRL-ISMC", "Improved DPRL-SMC"])


@settings(max_examples=50)
@given(names, paths)
def test_without_limits_the_feedback_changes_nothing(name, poses):
    """Told the command it gave (no limit acted), the controller computes the same numbers bit for bit
    as one never told: the paper's scenarios are unchanged by anti_windup."""
    told = make_controller(ControllerConfig().named(name))
    untold = make_controller(ControllerConfig().named(name))
    for k, (x, y, th) in enumerate(poses):
        ref = sample_from_motion(0.1 * k, 0.05 * k, 1.0, 0.5, 0.0, 0.0)
        a = told.step(Pose(x, y, th), ref, 0.01)
        assert told.applied(a.v, a.w) == (False, False)
        assert a == untold.step(Pose(x, y, th), ref, 0.01)


def test_the_limited_loop_is_the_one_held():
    ctrl = make_controller(ControllerConfig())
    ref = sample_from_motion(0.0, 0.0, 1.0, 0.0, 0.0, 0.0)
    ctrl.step(Pose(-1.0, 0.5, 0.3), ref, 0.01)
    out = ctrl.step(Pose(-1.0, 0.5, 0.3), ref, 0.01)
    assert ctrl.applied(0.5 * out.v, out.w) == (True, False)
    out = ctrl.step(Pose(-1.0, 0.5, 0.3), ref, 0.01)
    assert ctrl.applied(out.v, 0.0) == (False, True)
    assert ctrl.applied(0.0, 0.0) == (False, False), "a second verdict for the same step is ignored"
    off = make_controller(ControllerConfig(anti_windup=False))
    off.step(Pose(-1.0, 0.5, 0.3), ref, 0.01)
    assert off.applied(0.0, 0.0) == (False, False)


def limited_run(anti_windup: bool, duration: float = 30.0) -> tuple[list[float], list[float]]:
    """A reference at 1 m/s that the robot, capped at 0.5 m/s by the limits stage, can never catch:
    a permanent limit. Returns max(|s1|, |s2|) after the limits stage's verdict and the law's v per tick."""
    ctrl = make_controller(ControllerConfig(anti_windup=anti_windup))
    limits = LimitsConfig(v_max=0.5, w_max=1.0, a_max=2.0, alpha_max=10.0)
    h = 0.01  # [s]
    x, y, th = 0.0, 0.0, 0.0
    v_prev = w_prev = 0.0
    s_abs, v_raw = [], []
    for k in range(int(duration / h)):
        t = k * h
        ref = sample_from_motion(1.0 + t, 0.5, 1.0, 0.0, 0.0, 0.0)
        out = ctrl.step(Pose(x, y, th), ref, h)
        lim = limit_command(out.v, out.w, v_prev, w_prev, h, limits)
        ctrl.applied(lim.v, lim.w)
        v_prev, w_prev = lim.v, lim.w
        x, y, th = rk4_unicycle(x, y, th, lim.v, lim.w, t, h)
        assert isinstance(ctrl, DualLoopController)
        sx, sy, _ = ctrl.surfaces
        assert isinstance(sx, TvitsmSurface | IntegralSurface)
        assert isinstance(sy, TvitsmSurface | IntegralSurface)
        s_abs.append(max(abs(sx.value), abs(sy.value)))
        v_raw.append(out.v)
    return s_abs, v_raw


def test_under_a_permanent_limit_the_surfaces_stay_bounded():
    s_on, v_on = limited_run(True)
    s_off, v_off = limited_run(False)
    half = len(s_on) // 2
    # held: s stays where it was when the limit began to act (|s| is small then), however long the
    # limit lasts; the law's speed grows only with the real gap (the -g(e) term of Eq. 32)
    assert max(s_on) < 0.5 and max(s_on[half:]) <= max(s_on[:half]) + 1e-9
    # unheld: the integral grows with the ever-growing gap, and so does the speed asked for
    assert max(s_off[half:]) > 100.0 * max(s_on) and s_off[-1] > s_off[half]
    assert max(v_off) > 5.0 * max(v_on)


def test_a_limited_robot_recovers_without_overshoot_when_the_limit_lifts():
    """Capped for 10 s, then unlimited (the paper's setting): with anti-windup the robot joins the
    reference without passing it by more than a few centimetres; the wound-up integral drives it
    metres past."""

    def run(anti_windup: bool) -> float:
        ctrl = make_controller(ControllerConfig(anti_windup=anti_windup))
        tight = LimitsConfig(v_max=0.5, w_max=1.0, a_max=2.0, alpha_max=10.0)
        h, x, y, th, vp, wp, ahead = 0.01, 0.0, 0.0, 0.0, 0.0, 0.0, -math.inf
        for k in range(3000):
            t = k * h
            ref = sample_from_motion(1.0 + t, 0.0, 1.0, 0.0, 0.0, 0.0)
            out = ctrl.step(Pose(x, y, th), ref, h)
            v, w = out.v, out.w
            if t < 10.0:
                lim = limit_command(v, w, vp, wp, h, tight)
                v, w = lim.v, lim.w
                ctrl.applied(v, w)
            vp, wp = v, w
            x, y, th = rk4_unicycle(x, y, th, v, w, t, h)
            if t > 10.0:
                ahead = max(ahead, x - (1.0 + t + h))
        return ahead

    assert run(True) < 0.05
    assert run(False) > 1.0


def test_config_default_is_on_and_loads_from_the_table():
    from orchard_hil.control import load_controller_config

    assert ControllerConfig().anti_windup is True
    assert load_controller_config({"controller": {"anti_windup": False}}).anti_windup is False
    assert replace(ControllerConfig(), anti_windup=False).anti_windup is False


def test_heading_hold_keeps_theta_d_while_the_reference_rests():
    """At rest on the reference, (u1, u2) is the reaction to centimetre noise: theta_d must not follow it."""
    import numpy as np

    rng = np.random.default_rng(3)
    held = make_controller(ControllerConfig(heading_hold_speed=0.1))
    free = make_controller(ControllerConfig())
    thetas_held, thetas_free = [], []
    for k in range(200):
        moving = k < 100
        ref = sample_from_motion(0.01 * min(k, 100), 0.0, 1.0 if moving else 0.0, 0.0, 0.0, 0.0)
        nx, ny = rng.normal(0.0, 0.001, 2)  # [m] estimate noise: |(u1, u2)| stays well below 0.1 m/s
        pose = Pose(ref.x + nx, ref.y + ny, 0.0)
        thetas_held.append(held.step(pose, ref, 0.01).diagnostics.theta_d)
        thetas_free.append(free.step(pose, ref, 0.01).diagnostics.theta_d)
    assert thetas_held[:100] == thetas_free[:100], "above the hold speed nothing changes"
    assert max(abs(t) for t in thetas_held[100:]) < 0.2
    assert max(abs(t) for t in thetas_free[100:]) > 1.5


def test_heading_hold_loads_and_rejects_negative():
    from orchard_hil.control import load_controller_config
    from protocols.configfile import ConfigError

    assert load_controller_config({"controller": {"heading_hold_speed": 0.1}}).heading_hold_speed == 0.1
    with pytest.raises(ConfigError, match="heading_hold_speed"):
        load_controller_config({"controller": {"heading_hold_speed": -1.0}})

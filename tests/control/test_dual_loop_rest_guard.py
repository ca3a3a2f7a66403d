"""No turn-round at rest (``controller.rest_guard_speed``, docs/CONTROL_LAW.md section 2, Eq. R1-R2).

Closed loops here are pure math: the law against an exact unicycle (Eq. 6) stepped at 100 Hz, the
reference a straight row along +x at 0.8 m/s decelerating to rest at 0.5 m/s^2 (ci_short's end of
row), the robot a few centimetres ahead of it when the deceleration begins.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, replace
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from orchard_hil.control import ControllerConfig, Pose, make_controller
from orchard_hil.control.angles import wrap
from orchard_hil.control.config import load_controller_config
from orchard_hil.control.types import ControlOutput
from orchard_hil.trajectory.base import ReferenceSample, sample_from_motion
from protocols.configfile import ConfigError

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
H = 0.01  # [s] the loop period
SPEED = 0.8  # [m/s] the row speed
DECEL = 0.5  # [m/s^2]


def deployed(guard: float | None = None) -> ControllerConfig:
    """ci_short.toml's [controller] (the deployed tuning), with another rest_guard_speed if given."""
    config = load_controller_config(tomllib.loads((CONFIGS / "ci_short.toml").read_text()))
    return config if guard is None else replace(config, rest_guard_speed=guard)


def stopping_reference(t: float) -> ReferenceSample:
    """A row along +x at SPEED from x = 0, decelerating at DECEL from t = 0 to rest (then holding)."""
    t_stop = SPEED / DECEL
    tc = min(max(t, 0.0), t_stop)
    x = SPEED * tc - 0.5 * DECEL * tc * tc
    v = SPEED - DECEL * tc
    return sample_from_motion(x, 0.0, v, 0.0, -DECEL if 0.0 <= t < t_stop else 0.0, 0.0)


@dataclass(frozen=True)
class Step:
    pose: Pose
    ref: ReferenceSample
    out: ControlOutput


def end_of_row(
    config: ControllerConfig, ahead: float, lateral: float, heading: float, seconds: float = 4.0
) -> list[Step]:
    """The law against an exact unicycle through the row's final deceleration, from ``ahead`` [m]
    ahead of and ``lateral`` [m] beside the reference, ``heading`` [rad] off the row. The robot
    first tracks 1 s of the row at full speed (the outer integrals are those of tracking)."""
    ctrl = make_controller(config)
    x, y, theta = -SPEED + ahead, lateral, heading
    steps: list[Step] = []
    for k in range(int((1.0 + seconds) / H)):
        t = k * H - 1.0
        ref = stopping_reference(t) if t >= 0.0 else sample_from_motion(SPEED * t, 0.0, SPEED, 0.0, 0.0, 0.0)
        pose = Pose(x, y, theta)
        out = ctrl.step(pose, ref, H)
        steps.append(Step(pose, ref, out))
        ctrl.applied(out.v, out.w)
        x += out.v * math.cos(theta) * H  # Eq. (6), the command held over the period
        y += out.v * math.sin(theta) * H
        theta = wrap(theta + out.w * H)
    return steps


offsets = (st.floats(0.02, 0.10), st.floats(-0.03, 0.03), st.floats(-0.2, 0.2))


def test_the_paper_law_turns_round_at_the_end_of_the_row():
    """The defect the guard answers, reproduced in the pure loop: 5 cm ahead, Eq. (9) turns theta_d by
    pi as the reference comes to rest and the robot turns round."""
    steps = end_of_row(deployed(0.0), 0.05, 0.0, 0.0)
    assert max(abs(s.out.diagnostics.theta_e) for s in steps) > 3.0
    assert max(abs(s.pose.theta) for s in steps) > math.pi / 2


@settings(max_examples=40, deadline=None)
@given(*offsets)
def test_at_rest_ahead_of_the_reference_the_robot_never_turns_round(ahead, lateral, heading):
    """With the guard: every command keeps theta_d within pi/2 of the heading and v >= 0, and the robot
    ends within pi/2 of where it pointed, short of or at the reference's end instead of past it."""
    steps = end_of_row(deployed(), ahead, lateral, heading)
    for s in steps:
        assert s.out.v >= 0.0
        assert abs(s.out.diagnostics.theta_e) <= math.pi / 2 + 1e-12
    assert max(abs(wrap(s.pose.theta - heading)) for s in steps) < math.pi / 2
    goal = stopping_reference(10.0)
    assert steps[-1].pose.x - goal.x < ahead + 0.05, "it stops, it does not drive on"


@settings(max_examples=40, deadline=None)
@given(*offsets)
def test_off_is_the_paper_law_bit_for_bit(ahead, lateral, heading):
    """rest_guard_speed = 0: every step is Eq. (9) exactly (or the heading hold's theta_d), also where
    the guard would act, and the outputs equal those of a config that never names the key."""
    config = deployed(0.0)
    unnamed = load_controller_config(
        {
            "controller": {
                k: v
                for k, v in tomllib.loads((CONFIGS / "ci_short.toml").read_text())["controller"].items()
                if k != "rest_guard_speed"
            }
        }
    )
    assert unnamed == config
    steps = end_of_row(config, ahead, lateral, heading)
    previous: float | None = None
    for s in steps:
        d = s.out.diagnostics
        assert s.out.v == math.sqrt(d.u1 * d.u1 + d.u2 * d.u2)
        if s.out.v >= config.heading_hold_speed or previous is None:
            assert d.theta_d == math.atan2(d.u2, d.u1)
        else:
            assert d.theta_d == previous
        previous = d.theta_d


@settings(max_examples=40, deadline=None)
@given(
    st.floats(0.4 * (1.0 + 1e-9), 1.5),
    st.floats(-math.pi, math.pi),
    st.floats(-0.5, 0.5),
    st.floats(-0.5, 0.5),
    st.floats(-math.pi, math.pi),
)
def test_while_the_reference_moves_it_never_engages(speed, direction, dx, dy, heading):
    """A reference faster than rest_guard_speed (the deployed 0.4 m/s), the robot anywhere within 0.5 m
    of it and pointing anywhere (ahead of it and facing back too): the command is the paper law's, bit
    for bit. (Not "at" 0.4: a velocity built from 0.4 by cos and sin can come out 0.39999999999999997
    long, which the guard's strict ``<`` rightly takes for slower.)"""
    on, off = make_controller(deployed()), make_controller(deployed(0.0))
    assert deployed().rest_guard_speed == 0.4
    vx, vy = speed * math.cos(direction), speed * math.sin(direction)
    x, y, theta = dx, dy, heading
    for k in range(200):
        ref = sample_from_motion(vx * k * H, vy * k * H, vx, vy, 0.0, 0.0)
        pose = Pose(x, y, theta)
        a, b = on.step(pose, ref, H), off.step(pose, ref, H)
        assert (a.v, a.w, a.diagnostics) == (b.v, b.w, b.diagnostics)
        on.applied(a.v, a.w)
        off.applied(b.v, b.w)
        x += a.v * math.cos(theta) * H
        y += a.v * math.sin(theta) * H
        theta = wrap(theta + a.w * H)


def test_without_a_held_heading_it_holds_the_robots_own():
    """The first step (nothing held yet) with the robot ahead of a reference at rest: theta_d is the
    robot's heading and v = 0 (the request points straight back)."""
    ctrl = make_controller(ControllerConfig(rest_guard_speed=0.3))
    out = ctrl.step(Pose(0.5, 0.0, 0.3), sample_from_motion(0.0, 0.0, 0.0, 0.0, 0.0, 0.0), H)
    assert out.diagnostics.theta_d == 0.3
    assert out.v == 0.0
    assert math.cos(math.atan2(out.diagnostics.u2, out.diagnostics.u1) - 0.3) < 0.0


def test_config_default_off_loads_and_rejects_negative():
    assert ControllerConfig().rest_guard_speed == 0.0
    assert load_controller_config({"controller": {"rest_guard_speed": 0.3}}).rest_guard_speed == 0.3
    with pytest.raises(ConfigError, match="rest_guard_speed"):
        load_controller_config({"controller": {"rest_guard_speed": -0.1}})
    for name in ("ci_short", "robot", "identify_drive", "bypass_emulated", "bypass_emulated_nodist"):
        data = tomllib.loads((CONFIGS / f"{name}.toml").read_text())
        assert load_controller_config(data).rest_guard_speed == 0.4, name

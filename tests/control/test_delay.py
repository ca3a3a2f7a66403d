"""Input-delay prediction and the actuator-lag lead (docs/CONTROL_LAW.md section 18, Eq. D1-D11)."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from orchard_hil.control import ControllerConfig, Pose, make_controller
from orchard_hil.control.delay import CommandBuffer, DelayConfig, SentCommand, lag_lead, predict
from orchard_hil.trajectory.base import sample_from_motion
from protocols.configfile import ConfigError, from_dict

ROOT = Path(__file__).resolve().parents[2]

rates_v = st.floats(-1.5, 1.5)
rates_w = st.floats(-2.0, 2.0)
coords = st.floats(-100, 100)
angles = st.floats(-math.pi, math.pi)
taus = st.sampled_from([0.0, 0.02, 0.08, 0.3])


@st.composite
def histories(draw: st.DrawFn) -> tuple[list[SentCommand], float, float]:
    """Commands sent every 10 ms up to t, and a delay of up to 0.3 s."""
    n = draw(st.integers(1, 40))
    t = 10.0
    cmds = [SentCommand(t - 0.01 * (n - k), draw(rates_v), draw(rates_w)) for k in range(n)]
    return cmds, t, draw(st.floats(0.0, 0.3))


def heading_integral(w0: float, cmds: list[SentCommand], t: float, delay: float, tau: float) -> float:
    """The closed form of the heading change over [t, t + delay] (Eq. D3 integrated)."""
    acting = [c for c in cmds if c.t <= t - delay]
    later = [c for c in cmds if t - delay < c.t < t]
    target = acting[-1].w if acting else w0
    a, w, total = t, w0, 0.0
    for b, nxt in [(c.t + delay, c.w) for c in later] + [(t + delay, None)]:
        span = b - a
        if tau > 0:
            total += target * span + (w - target) * tau * -math.expm1(-span / tau)
            w = target + (w - target) * math.exp(-span / tau)
        else:
            total += target * span
            w = target
        a = b
        if nxt is not None:
            target = nxt
    return total


@settings(max_examples=80)
@given(coords, coords, angles, rates_v, rates_w, histories(), taus)
def test_zero_delay_is_the_estimate(x, y, th, v, w, hist, tau):
    cmds, t, _ = hist
    p = predict(x, y, th, v, w, cmds, t, 0.0, tau)
    assert (p.x, p.y, p.theta, p.v, p.w) == (x, y, th, v, w)


@settings(max_examples=80)
@given(rates_v, rates_w, histories(), taus)
def test_the_heading_is_the_integral_of_the_lagged_rate(v, w, hist, tau):
    cmds, t, delay = hist
    p = predict(0.0, 0.0, 0.0, v, w, cmds, t, delay, tau)
    expected = heading_integral(w, cmds, t, delay, tau)
    assert math.remainder(p.theta - expected, 2 * math.pi) == pytest.approx(0.0, abs=1e-9)


@settings(max_examples=60)
@given(coords, coords, angles, angles, rates_v, rates_w, histories(), taus)
def test_prediction_commutes_with_rigid_motions(x, y, th, rot, v, w, hist, tau):
    cmds, t, delay = hist
    base = predict(0.0, 0.0, 0.0, v, w, cmds, t, delay, tau)
    moved = predict(x, y, th, v, w, cmds, t, delay, tau)
    c, s = math.cos(th), math.sin(th)
    assert moved.x == pytest.approx(x + c * base.x - s * base.y, abs=1e-9)
    assert moved.y == pytest.approx(y + s * base.x + c * base.y, abs=1e-9)
    assert math.remainder(moved.theta - th - base.theta, 2 * math.pi) == pytest.approx(0.0, abs=1e-9)
    assert (moved.v, moved.w) == (base.v, base.w)


@settings(max_examples=60)
@given(rates_v, rates_w, st.floats(0.0, 0.3), taus)
def test_steady_motion_is_the_exact_arc(v, w, delay, tau):
    """Commands equal to the rates already reached: the arc of radius v / w (Eq. 2) over the delay."""
    cmds = [SentCommand(10.0 - 0.01 * k, v, w) for k in range(40, 0, -1)]
    p = predict(0.0, 0.0, 0.0, v, w, cmds, 10.0, delay, tau)
    if abs(w) > 1e-9:
        ex, ey = v / w * math.sin(w * delay), v / w * (1 - math.cos(w * delay))
    else:
        ex, ey = v * delay, 0.0
    assert (p.x, p.y) == (pytest.approx(ex, abs=1e-9), pytest.approx(ey, abs=1e-9))
    assert (p.v, p.w) == (pytest.approx(v), pytest.approx(w))


@settings(max_examples=40)
@given(rates_v, rates_w, histories(), taus)
def test_finer_steps_converge(v, w, hist, tau):
    cmds, t, delay = hist
    coarse = predict(0.0, 0.0, 0.0, v, w, cmds, t, delay, tau, max_step=0.005)
    fine = predict(0.0, 0.0, 0.0, v, w, cmds, t, delay, tau, max_step=0.0005)
    assert math.hypot(coarse.x - fine.x, coarse.y - fine.y) < 1e-4


@settings(max_examples=40)
@given(rates_v, rates_w, histories(), taus, rates_v, rates_w)
def test_only_the_acting_and_pending_commands_matter(v, w, hist, tau, v_new, w_new):
    """Commands before the acting one, and the one being sent now, do not change the prediction."""
    cmds, t, delay = hist
    older = [SentCommand(cmds[0].t - 1.0, 9.0, -9.0), *cmds]
    acting = [c for c in cmds if c.t <= t - delay]
    if not acting:
        older = cmds  # without an acting command the oldest one would become it
    now = [*cmds, SentCommand(t, v_new, w_new)]
    ref = predict(0.0, 0.0, 0.0, v, w, cmds, t, delay, tau)
    assert predict(0.0, 0.0, 0.0, v, w, older, t, delay, tau) == ref
    assert predict(0.0, 0.0, 0.0, v, w, now, t, delay, tau) == ref


def test_the_lag_slows_the_change_of_rate():
    """From rest, a full command: the rate reached after the delay is 1 - exp(-D / tau) of it."""
    cmds = [SentCommand(10.0 - 0.01 * k, 1.0, 1.0) for k in range(40, 0, -1)]
    p = predict(0.0, 0.0, 0.0, 0.0, 0.0, cmds, 10.0, 0.1, 0.08)
    assert p.w == pytest.approx(1 - math.exp(-0.1 / 0.08))
    assert p.v == pytest.approx(1 - math.exp(-0.1 / 0.08))
    assert 0 < p.x < 0.1


@settings(max_examples=40)
@given(st.lists(st.tuples(rates_v, rates_w), min_size=1, max_size=80), st.floats(0.0, 0.3))
def test_the_buffer_keeps_what_any_prediction_up_to_keep_needs(cmds, delay):
    keep = 0.3
    buf = CommandBuffer(keep)
    full = []
    for k, (v, w) in enumerate(cmds):
        buf.push(0.01 * k, v, w)
        full.append(SentCommand(0.01 * k, v, w))
    t = 0.01 * len(cmds)
    assert predict(0, 0, 0, 0.3, 0.1, buf.commands, t, delay, 0.08) == predict(
        0, 0, 0, 0.3, 0.1, full, t, delay, 0.08
    )
    assert len(buf) <= round(keep / 0.01) + 2


def test_the_buffer_refuses_time_going_back():
    buf = CommandBuffer(0.2)
    buf.push(1.0, 0.0, 0.0)
    with pytest.raises(ValueError):
        buf.push(0.5, 0.0, 0.0)


# -- the lead of Eq. (D11) ---------------------------------------------------------------------------


def lagged(commands: list[float], dt: float, tau: float, w0: float = 0.0) -> list[float]:
    """The rate a first-order lag reaches at the end of each held command (the chassis of Eq. D1)."""
    a = math.exp(-dt / tau)
    out, w = [], w0
    for c in commands:
        w = a * w + (1 - a) * c
        out.append(w)
    return out


@settings(max_examples=60)
@given(st.floats(-5, 5), st.sampled_from([0.01, 0.02, 0.005]), st.floats(0.01, 0.3))
def test_a_ramp_is_followed_without_the_standing_lag_error(slope, dt, tau):
    n = math.ceil(25 * tau / dt)  # the start (no lead on the first step) has decayed by exp(-25)
    desired = [slope * dt * k for k in range(n)]
    plain = lagged(desired, dt, tau)
    led, prev = [], None
    for d in desired:
        led.append(lag_lead(d, prev, dt, tau))
        prev = d
    lead = lagged(led, dt, tau)
    # the plain lag trails the ramp by slope * dt / (1 - a) - slope * dt; the lead cancels it
    k = n - 1
    target_next = slope * dt * (k + 1)
    assert lead[k] == pytest.approx(target_next, abs=1e-9 * (1 + abs(slope)))
    assert abs(plain[k] - target_next) >= 0.99 * abs(slope) * dt / -math.expm1(-dt / tau) - 1e-9


@given(st.floats(-5, 5), st.floats(-5, 5), st.floats(0.001, 0.1))
def test_no_lead_without_a_lag_or_a_previous_step(desired, previous, dt):
    assert lag_lead(desired, previous, dt, 0.0) == desired
    assert lag_lead(desired, None, dt, 0.08) == desired
    assert lag_lead(desired, previous, 0.0, 0.08) == desired


def test_the_controller_leads_only_with_a_delay_mode_and_a_time_constant():
    ref = sample_from_motion(0.0, 0.0, 0.5, 0.0, 0.0, 0.0)
    poses = [Pose(-0.2, 0.1 * k, 0.3 - 0.05 * k) for k in range(5)]

    def run(cfg: ControllerConfig) -> list[float]:
        ctrl = make_controller(cfg)
        return [ctrl.step(p, ref, 0.01).w for p in poses]

    base = run(ControllerConfig())
    off = run(ControllerConfig(delay=DelayConfig(mode="off", actuator_time_constant=0.08)))
    no_tau = run(ControllerConfig(delay=DelayConfig(mode="fixed", actuator_time_constant=0.0)))
    led = run(ControllerConfig(delay=DelayConfig(mode="fixed", actuator_time_constant=0.08)))
    assert off == base and no_tau == base
    assert led[0] == base[0] and led[1:] != base[1:]


def test_delay_config_checks_its_keys():
    assert from_dict(DelayConfig, {"mode": "measured", "seconds": 0.05}).mode == "measured"
    for bad in ({"mode": "on"}, {"seconds": -0.1}, {"window": 0}, {"prediction_step": 0.0}):
        with pytest.raises(ConfigError):
            from_dict(DelayConfig, bad, "controller.delay")


@pytest.mark.parametrize("scenario", ["paper_sine.toml", "bypass.toml"])
def test_simulate_with_the_delay_off_gives_the_paper_numbers_unchanged(scenario, tmp_path):
    """mode = "off" with every other delay key set is the law as written: the same JSON as without
    the table (and the shipped scenarios, which have no table, are today's numbers)."""
    src = (ROOT / "configs" / scenario).read_text()
    off = tmp_path / scenario
    off.write_text(src + '\n[controller.delay]\nmode = "off"\nseconds = 0.2\nactuator_time_constant = 0.08\n')

    def simulate(path: Path) -> dict:
        out = subprocess.run(
            [sys.executable, "-m", "orchard_hil", "simulate", str(path), "--json", "--no-log"],
            capture_output=True,
            text=True,
            check=True,
            cwd=tmp_path,
        )
        return json.loads(out.stdout)

    assert simulate(off) == simulate(ROOT / "configs" / scenario)

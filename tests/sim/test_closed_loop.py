"""Closed loop on the simulated clock: every controller settles on the paper's sine, |s3| stays
inside M / k42 on the bypass with the disturbance, 100 Hz agrees with 1 kHz, runs are repeatable."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from orchard_hil.control import ControllerConfig
from orchard_hil.control.factory import make_reaching_law
from orchard_hil.control.reaching import ImprovedDoublePowerReaching
from orchard_hil.control.types import REJECTED_INPUT, ControlOutput, Pose
from orchard_hil.sim import SimulationError, load_scenario, run_controller, simulate
from orchard_hil.trajectory import ReferenceSample, paper_sine

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
SLIDING = [
    "ERL-TVITSMC",
    "PRL-TVITSMC",
    "DPRL-TVITSMC",
    "Improved DPRL-TVITSMC",
    "Improved DPRL-SMC",
    "Improved DPRL-ISMC",
    "Improved DPRL-ITSMC",
]


@pytest.fixture(scope="module")
def sine():
    return load_scenario(CONFIGS / "paper_sine.toml")


@pytest.mark.parametrize("name", SLIDING)
def test_every_sliding_mode_controller_settles_on_the_sine_at_1_khz(sine, name):
    result = run_controller(sine.with_overrides(rate=1000.0), sine.controller.named(name))
    m, d = result.metrics, result.run.diag
    assert m.settling_x is not None and m.settling_y is not None and m.settling_theta is not None
    assert max(m.settling_x, m.settling_y, m.settling_theta) < 15.0
    tail = result.run.t > 15.0
    assert np.max(np.abs(d["x_e"][tail])) < 0.01 and np.max(np.abs(d["y_e"][tail])) < 0.01
    assert np.max(np.abs(d["theta_e"][tail])) < 0.01


@pytest.mark.parametrize("name", [n for n in SLIDING if n != "Improved DPRL-ITSMC"])
def test_at_100_hz_all_but_itsmc_settle(sine, name):
    m = run_controller(sine, sine.controller.named(name)).metrics
    assert None not in (m.settling_x, m.settling_y, m.settling_theta)


def test_itsmc_hard_sign_chatters_at_100_hz(sine):
    """Table 7's ITSMC uses sgn, not tanh: sampled at 100 Hz its heading keeps a limit cycle."""
    itsmc = run_controller(sine, sine.controller.named("Improved DPRL-ITSMC"))
    tvitsm = run_controller(sine, sine.controller)
    assert itsmc.metrics.settling_x is not None and itsmc.metrics.settling_y is not None
    tail = itsmc.run.t > 15.0
    assert 0.01 < np.max(np.abs(itsmc.run.diag["theta_e"][tail])) < 0.05
    assert itsmc.metrics.chatter_w > 3 * tvitsm.metrics.chatter_w


def test_pure_pursuit_converges_onto_the_path(sine):
    result = run_controller(sine, sine.controller.named("Pure pursuit (RPP)"))
    tail = result.run.t > 10.0
    assert np.max(np.abs(result.cross_track[tail])) < 0.05
    assert result.metrics.settling_s1 is None  # no surfaces to settle


def test_bypass_s3_stays_inside_the_disturbance_bound():
    sc = load_scenario(CONFIGS / "bypass.toml").with_overrides(duration=60.0)
    result = run_controller(sc, sc.controller)
    law = make_reaching_law(sc.controller, 2)
    assert isinstance(law, ImprovedDoublePowerReaching)  # the scenario's law, the one with a bound
    bound = law.disturbance_bound(sc.simulate.disturbance.amplitude)
    assert bound == pytest.approx(0.1)
    t, s3 = result.run.t, result.run.diag["s3"]
    window = (t >= 35.0) & (t <= 45.0)
    assert np.max(np.abs(result.run.disturbance[window])) == pytest.approx(0.5, rel=1e-3)  # it was applied
    after_transient = t > 5.0
    assert np.max(np.abs(s3[after_transient])) < bound
    assert result.metrics.peak_s3_after == np.max(np.abs(s3[t >= 5.0]))
    assert np.max(np.abs(s3[window])) < bound
    assert np.max(np.abs(result.cross_track[after_transient])) < 0.05


@pytest.mark.parametrize("init,tolerance", [("zero", 0.07), ("first_input", 0.03)])
def test_100_hz_agrees_with_1_khz(sine, init, tolerance):
    cfg = replace(sine.controller, differentiator_init=init)
    fast = run_controller(sine.with_overrides(rate=1000.0), cfg).metrics
    slow = run_controller(sine.with_overrides(rate=100.0), cfg).metrics
    for key in (
        "iae_position",
        "ise_position",
        "itae_position",
        "iae_heading",
        "ise_heading",
        "itae_heading",
    ):
        a, b = getattr(slow, key), getattr(fast, key)
        assert abs(a - b) <= tolerance * b, key
    for key in ("settling_x", "settling_y", "settling_theta"):
        a, b = getattr(slow, key), getattr(fast, key)
        assert abs(a - b) <= 0.03 * b, key


def test_the_same_config_gives_the_same_numbers(sine):
    a = run_controller(sine, sine.controller)
    b = run_controller(sine, sine.controller)
    assert a.metrics == b.metrics
    assert np.array_equal(a.run.w, b.run.w) and np.array_equal(a.run.diag["s3"], b.run.diag["s3"])


def test_ticks_are_on_the_grid_and_the_horizon_is_included():
    run = simulate(make(), paper_sine(), rate=30.0, duration=2.0)
    assert len(run.t) == 61 and run.t[-1] == pytest.approx(2.0)
    assert np.allclose(np.diff(run.t), 1 / 30.0)


def make():
    from orchard_hil.control import make_controller

    return make_controller(ControllerConfig())


class _Broken:
    name = "broken"

    def reset(self) -> None:
        pass

    def step(self, pose: Pose, ref: ReferenceSample, dt: float) -> ControlOutput:
        return ControlOutput(float("nan"), 0.0, REJECTED_INPUT.diagnostics)

    def applied(self, v: float, w: float) -> tuple[bool, bool]:
        return False, False


def test_a_non_finite_command_stops_the_run_with_one_line():
    with pytest.raises(SimulationError, match=r"broken: non-finite command \(v=nan, w=0.0\) at t=0.000 s"):
        simulate(_Broken(), paper_sine(), rate=100.0, duration=1.0)

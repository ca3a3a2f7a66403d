"""The deployed tuning of configs/ci_short.toml against the emulated chassis, in process, over seeds.

The real tick (EKF on the emulator's GNSS, IMU and odometry; host limits; supervisor) against the
emulator's World on a simulated clock: the scenario's [check] bounds must hold with margin for every
emulator seed, scored on the true pose. ``python3 tests/control/deployed_scoring.py --study`` prints
the option study behind the gains.
"""

from __future__ import annotations

import pytest

from deployed_scoring import load, run_scenario

MARGIN = 0.5  # the figures must stay below half of each [check] bound


@pytest.mark.parametrize("seed", [1, 2, 3, 4, 5])
def test_ci_short_meets_its_check_bounds_with_margin(seed):
    host, _ = load("ci_short.toml")
    score = run_scenario("ci_short.toml", seed)
    assert "end of trajectory" in score.ended
    assert score.cross_rms < MARGIN * host.check.max_cross_track_rms
    assert score.final < MARGIN * host.check.max_final_position_error
    assert score.heading_rms < MARGIN * host.check.max_heading_rms


def test_without_anti_windup_the_same_run_fails():
    """The anti-windup is what makes the difference: off, the wound-up integrals overshoot by metres."""
    host, _ = load("ci_short.toml")
    score = run_scenario("ci_short.toml", 7, **{"controller.anti_windup": False})
    assert score.cross_rms > host.check.max_cross_track_rms

"""The deployed tuning of configs/ci_short.toml against the emulated chassis, in process, over seeds.

The real tick (EKF on the emulator's GNSS, IMU and odometry; host limits; supervisor) against the
emulator's World on a simulated clock: the scenario's [check] bounds must hold with margin for every
emulator seed, scored on the true pose. ``python3 tests/control/deployed_scoring.py --study`` prints
the option study behind the gains.
"""

from __future__ import annotations

from collections.abc import Callable

import pytest
from deployed_scoring import Score, load, run_scenario
from procs import in_processes

MARGIN = 0.5  # the figures must stay below half of each [check] bound
SEEDS = [1, 2, 3, 4, 5]


@pytest.fixture(scope="module")
def scores():
    """Every run the tests below score (independent and seeded), on the machine's cores at once, the
    long bypass first."""
    runs: dict[str, tuple[Callable[..., Score], dict[str, object]]]
    runs = {"bypass": (run_scenario, {"scenario": "bypass_emulated.toml"})}
    runs |= {f"seed {seed}": (run_scenario, {"scenario": "ci_short.toml", "seed": seed}) for seed in SEEDS}
    no_windup: dict[str, object] = {"scenario": "ci_short.toml", "seed": 7, "controller.anti_windup": False}
    runs["no anti-windup"] = (run_scenario, no_windup)
    return in_processes(runs)


@pytest.mark.parametrize("seed", SEEDS)
def test_ci_short_meets_its_check_bounds_with_margin(scores, seed):
    host, _ = load("ci_short.toml")
    score = scores[f"seed {seed}"]
    assert "end of trajectory" in score.ended
    assert score.cross_rms < MARGIN * host.check.max_cross_track_rms
    assert score.final < MARGIN * host.check.max_final_position_error
    assert score.heading_rms < MARGIN * host.check.max_heading_rms


def test_without_anti_windup_the_same_run_fails(scores):
    """The anti-windup is what makes the difference: off, the wound-up integrals overshoot by metres."""
    host, _ = load("ci_short.toml")
    score = scores["no anti-windup"]
    assert score.cross_rms > host.check.max_cross_track_rms


def test_bypass_with_the_disturbance_stays_in_the_sliding_band(scores):
    """The paper's 8-row bypass on the emulated chassis with d(t) = 0.5 sin(2 pi t) on 35..45 s:
    |s3| stays inside M / k42 (Eq. 45-47) while d acts, and the [check] bounds hold with margin."""
    from orchard_hil.control.factory import make_reaching_law
    from orchard_hil.control.reaching import ImprovedDoublePowerReaching

    host, emu = load("bypass_emulated.toml")
    law = make_reaching_law(host.controller, 2)
    assert isinstance(law, ImprovedDoublePowerReaching)  # the scenario's law, the one with a bound
    bound = law.disturbance_bound(emu.disturbance.amplitude)
    assert bound == pytest.approx(0.1)
    score = scores["bypass"]
    assert "end of trajectory" in score.ended
    assert 0.0 < score.s3_peak_d < bound
    assert score.cross_rms < MARGIN * host.check.max_cross_track_rms
    assert score.final < MARGIN * host.check.max_final_position_error
    assert score.heading_rms < MARGIN * host.check.max_heading_rms

"""The closed-loop what-if (``replay --what-if``): a session made by the closed-loop runner on a known
chassis, twinned on that chassis, must reproduce its own figures and predict another config's
figures against actually running that config; bad sessions give one-line errors.

The long study with real ``emulate --check`` runs is ``benchmarks/whatif_study.py``.
"""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
from pathlib import Path

import numpy as np
import pytest
from procs import HOST, in_process

from orchard_hil.log import SessionLog
from orchard_hil.replay.whatif import (
    ResidualDisturbance,
    format_whatif,
    tracking_phase,
    twin_scores,
    what_if,
)
from orchard_hil.twin import RunOptions, closed_loop, load, with_seed
from orchard_hil.twin.statistics import lowpass, robust_std, speed_residual, white_noise_std

REPO = Path(__file__).resolve().parents[2]
CHASSIS = """[emulator.chassis]
track_width = 0.6
motor_time_constant = 0.12
max_wheel_accel = 2.0
"""
SLOW = {"controller.channels.k": [0.6, 0.6, 3.0]}


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    """A session logged on a 120 ms chassis with the shipped gains, and the chassis file."""
    tmp = tmp_path_factory.mktemp("whatif")
    chassis = tmp / "chassis.toml"
    chassis.write_text(CHASSIS)
    text = (REPO / "configs" / "ci_short.toml").read_text().replace("row_length = 6.0", "row_length = 3.0")
    scenario = tmp / "short.toml"  # ci_short with 3 m rows: 13 s of driving
    scenario.write_text(text)
    host, emu = load(scenario)
    emu = dataclasses.replace(
        emu, chassis=dataclasses.replace(emu.chassis, motor_time_constant=0.12, max_wheel_accel=2.0)
    )
    session = tmp / "a.mcap"
    closed_loop(host, emu, RunOptions(duration=20.0, log_path=session, command_delay=0))
    other = tmp / "slow.toml"
    other.write_text(text.replace("k = [1.0, 1.0, 3.0]", "k = [0.6, 0.6, 3.0]") + "\n[twin]\nseeds = 3\n")
    return scenario, session, chassis, other, host, emu


def test_noise_figures_of_known_noise():
    rng = np.random.default_rng(3)
    t = np.arange(0, 20, 0.01)
    smooth = np.sin(0.5 * t)
    noisy = smooth + 0.01 * rng.standard_normal(t.size)
    assert white_noise_std(noisy) == pytest.approx(0.01, rel=0.1)
    assert robust_std(0.2 * rng.standard_normal(5000)) == pytest.approx(0.2, rel=0.05)
    _, low = lowpass(t, noisy, 2.0)
    assert np.std(low[50:-50] - smooth[50:-50]) < 0.004  # the noise gone, the signal kept


def test_tracking_phase():
    assert tracking_phase([(0.3, "tracking"), (5.0, "degraded"), (6.0, "tracking"), (20.0, "stopping")]) == (
        0.3,
        20.0,
    )
    assert tracking_phase([(1.0, "fault")]) is None
    assert tracking_phase([(1.0, "tracking")]) == (1.0, math.inf)


@pytest.fixture(scope="module")
def prediction(study):
    """The what-if of the slow gains from the session, and the slow gains actually run (seeds 11-13)."""
    scenario, session, chassis, other, host, emu = study
    report = what_if(session, other, chassis_path=chassis)
    host_b, _ = load(scenario, **SLOW)
    actual = [
        twin_scores(
            closed_loop(host_b, with_seed(emu, s), duration=20.0, command_delay=0), host.check.transient
        )
        for s in (11, 12, 13)
    ]
    return report, actual


def test_what_if_reproduces_the_session_and_predicts_another_config(study, prediction):
    scenario, session, chassis, other, host, emu = study
    report, actual = prediction
    text = format_whatif(report)
    assert "model error" in text and "twin, slow.toml" in text
    logged, own, pred = report.logged, report.twin_logged.scores, report.twin_other.scores
    # the twin with the logged config reproduces the logged run's own figures: the cross-track
    # closely (light-tailed over seeds)
    assert own.cross_track_rms == pytest.approx(logged.cross_track_rms, rel=0.25)
    # the slow gains, predicted, against actually running them on the chassis (other seeds, medians)
    true_xt = float(np.median([a.true_cross_track_rms for a in actual]))
    assert pred.true_cross_track_rms == pytest.approx(true_xt, rel=0.2)
    assert pred.true_cross_track_rms > 1.2 * own.true_cross_track_rms  # the change is visible
    # the heading RMS is heavy-tailed and two-moded over seeds (whether Eq. (9) turns the reference
    # round as it comes to rest with the robot ahead: benchmarks/whatif_study.py --phases), so no
    # bound on one draw: the check is that the twin's heading is not biased the same way against
    # every real run of both configs. If the twin is right, the logged run is exchangeable with the
    # twin's 3 seeds of A (P(below all 3) = 1/4) and the 3 real runs of B with its 3 seeds of B
    # (P(all 3 below all 3) = 1 / C(6, 3) = 1/20), independently: the real runs all below (or all
    # above) the twin's in both has probability 2 * 1/4 * 1/20 = 2.5 %, the false-failure rate
    twin_a = [s.heading_rms for s in report.twin_logged.per_seed]
    twin_b = [s.heading_rms for s in report.twin_other.per_seed]
    real_b = [a.heading_rms for a in actual]
    assert len(twin_a) == len(twin_b) == len(real_b) == 3
    below = logged.heading_rms < min(twin_a) and max(real_b) < min(twin_b)
    above = logged.heading_rms > max(twin_a) and min(real_b) > max(twin_b)
    assert not (below or above), (logged.heading_rms, twin_a, real_b, twin_b)
    assert report.statistics.gnss_sigma == pytest.approx(emu.gnss.sigma_horizontal, rel=0.25)
    assert report.statistics.gyro_noise == pytest.approx(emu.imu.yaw_rate_noise, rel=0.25)
    # the twin's own link adds no delay: identify sees the chassis table's (0 ms here) on its log
    assert 0.0 <= report.statistics.link_latency < 0.003
    # its host timing replayed: a simulated clock's ticks, every one on time
    assert report.statistics.stalls == 0
    assert report.statistics.tick_periods[1:] == pytest.approx(1.0 / host.loop.rate_hz, abs=1e-9)


@pytest.mark.xfail(
    strict=True,
    reason="the twin predicts the slow gains' heading RMS low on this chassis: -21 % over these 3 seeds, "
    "-19 % at 12 twin seeds against 12 runs (0.0290 against 0.0359 rad). It passed (+1.0 %) only while "
    "one twin seed of 3 turned the reference round at the end (0.147 rad), which the deployed "
    "rest_guard_speed now prevents",
)
def test_what_if_predicts_the_heading_of_another_config_within_20_percent(prediction):
    """Deterministic (simulated clock, fixed seeds): strict, so a twin that gets it right shows."""
    report, actual = prediction
    heading = float(np.median([a.heading_rms for a in actual]))
    assert report.twin_other.scores.heading_rms == pytest.approx(heading, rel=0.2)


def test_cli_json_and_one_line_errors(study, tmp_path):
    _, session, chassis, other, _, _ = study
    one_seed = tmp_path / "one_seed.toml"
    one_seed.write_text(other.read_text().replace("seeds = 3", "seeds = 1\nmeasure_link = false"))
    cmd = [*HOST, "replay", str(session), "--what-if", str(one_seed)]
    run = subprocess.run(
        [*cmd, "--chassis", str(chassis), "--json"], cwd=REPO, capture_output=True, text=True, timeout=600
    )
    assert run.returncode == 0, run.stderr
    out = json.loads(run.stdout)
    assert out["closed_loop"] and len(out["twin_other_config"]["per_seed"]) == 1
    bare = tmp_path / "bare.mcap"
    with SessionLog(bare) as log:
        log.write("/events", 1, {"level": "info", "text": "nothing"})
    # the first refusal in a real process (its stderr is the whole of what the user sees, imports
    # and all), the others through the same entry point in this one: what they add is the check
    real = subprocess.run(
        [*HOST, "replay", str(bare), "--what-if", str(other), "--chassis", str(chassis)],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=120,
    )
    cases = [
        (real, "config"),
        (in_process([*cmd, "--chassis", str(tmp_path / "missing.toml")], REPO), "missing.toml"),
        (in_process([*cmd, "--chassis", str(other)], REPO), "chassis"),
    ]
    for r, word in cases:
        assert r.returncode == 2, (r.args, r.stderr)
        assert r.stderr.startswith("error: ") and len(r.stderr.strip().splitlines()) == 1 and word in r.stderr


def test_residuals_put_back_on_the_trajectory_clock():
    t = np.arange(0.0, 10.0, 0.01)
    d = ResidualDisturbance(t, np.sin(t), session_start=2.0)
    assert d(3.0) == 0.0  # the twin at rest before it tracks
    d.tracking_started(2.3)  # the twin starts 0.3 s later than the session did
    assert d(2.3) == pytest.approx(math.sin(2.0), abs=1e-4)
    assert d(5.3) == pytest.approx(math.sin(5.0), abs=1e-4)
    assert d(20.0) == 0.0  # past the session


def test_speed_residual_of_slip_the_wheels_do_not_see():
    t = np.arange(0.0, 10.0, 0.02)
    v = 0.5 + 0.3 * np.sin(t)
    lag = 0.03  # the wheel samples arrive 30 ms after they were measured
    ground = 0.9 * v  # 10 % slip
    dv = speed_residual(t, ground, t + lag, v, lag=lag)
    assert dv[50:] == pytest.approx(-0.1 * v[50:], abs=1e-3)
    assert speed_residual(t, np.abs(-v), t, -v)[5] == pytest.approx(0.0)  # reversing: unsigned speed

"""`orchard-hil identify`: the fits against sessions with known chassis parameters (recorded by the
closed-loop runner against the emulator), the unexcited drive, truncated and unusable logs. The long
study (lag 40/80/150 ms, latency 0/20/50 ms, ...) is benchmarks/identify_study.py."""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from emulator import physics
from emulator.config import EmulatorConfig, with_chassis_file
from emulator.world import World
from orchard_hil.identify.fit import (
    Array,
    Commands,
    SideFit,
    age_round_trip,
    apply_deadband,
    encoder_reading,
    fit_deadband,
    fit_side,
    lag_response,
    round_trip,
)
from orchard_hil.identify.pipeline import identify
from orchard_hil.identify.record import record_drive
from orchard_hil.identify.report import table
from orchard_hil.identify.session import SessionData, parse_gnss, read_session_data
from orchard_hil.log import read_session
from protocols.messages import Control, ControlAction, DriveCommand, Imu, WheelOdometry

#: one session exercising every identified parameter at once (values unlike the defaults)
TRUTH = {
    "motor_time_constant": 0.11,
    "command_latency": 0.03,
    "telemetry_latency": 0.015,
    "track_width_factor": 1.3,
    "icr_offset": 0.1,
}
GYRO_SCALE = 1.04
#: [s] the delay the host sees: the command's way out and the telemetry's return
HOST_SEEN = TRUTH["command_latency"] + TRUTH["telemetry_latency"]


def cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "orchard_hil", *args], capture_output=True, text=True, timeout=300
    )


@dataclass(frozen=True)
class Known:
    log: Path
    chassis_file: Path
    report: dict[str, Any]  # `identify --json`

    def estimate(self, name: str) -> dict[str, Any]:
        return self.report["estimates"][name]


@pytest.fixture(scope="module")
def known(tmp_path_factory: pytest.TempPathFactory) -> Known:
    """A drive with known parameters, identified by the real CLI (--json, --out)."""
    directory = tmp_path_factory.mktemp("identify")
    path = record_drive(directory / "known.mcap", chassis=TRUTH, imu={"yaw_rate_scale": GYRO_SCALE})
    out = directory / "chassis.toml"
    done = cli("identify", str(path), "--out", str(out), "--json")
    assert done.returncode == 0, done.stderr
    return Known(path, out, json.loads(done.stdout))


@settings(max_examples=25)
@given(
    tau=st.floats(0.02, 0.3),
    accel=st.floats(0.5, 6.0),
    steps=st.lists(st.floats(-1.2, 1.2), min_size=3, max_size=12),
)
def test_the_rate_limited_lag_matches_the_emulators_stepped_motor(
    tau: float, accel: float, steps: list[float]
) -> None:
    """The closed form the fit uses against the emulator's exact-step motor (Eq. (C5c)) at 0.1 ms."""
    hold = 0.2  # [s]
    commands = Commands(np.arange(len(steps), dtype=np.float64) * hold, np.array(steps))
    q: Array = np.arange(1, round(len(steps) * hold / 1e-4), dtype=np.float64) * 1e-4
    fitted = lag_response(commands, 1.0, tau, 0.0, q, accel)
    speed, stepped = 0.0, []
    for k in range(q.size):
        setpoint = steps[min(int((k * 1e-4 + 1e-9) // hold), len(steps) - 1)]
        speed = physics.motor_response(speed, setpoint, 1e-4, tau, accel, 100.0)
        stepped.append(speed)
    assert np.max(np.abs(fitted - np.array(stepped))) < 2e-3


def _deadband_drive(
    setpoints: Array, deadband: float
) -> tuple[dict[str, SideFit], dict[str, Commands], Array, dict[str, Array]]:
    """Encoder readings (50 Hz, 3 mm/s noise) of two sides with a known deadband, and their side fits."""
    period = 0.02
    commands = Commands(np.asarray(np.arange(setpoints.size) * 0.5, dtype=np.float64), setpoints)
    t: Array = np.arange(0.1, setpoints.size * 0.5, period, dtype=np.float64)
    rng = np.random.default_rng(3)
    y = {
        name: encoder_reading(apply_deadband(commands, deadband), 1.0, 0.1, 0.04, t, period, 2.0)
        + rng.normal(0.0, 0.003, t.size)
        for name in ("left", "right")
    }
    sides = {name: fit_side(name, commands, t, y[name], period) for name in ("left", "right")}
    return sides, {"left": commands, "right": commands}, t, y


def test_the_deadband_is_fitted_when_setpoints_cross_it_and_named_otherwise() -> None:
    """Eq. (C5b): setpoints near 0 in and out of a 30 mm/s deadband determine it; a drive whose
    setpoints never come near 0 does not."""
    rng = np.random.default_rng(1)
    near_zero: Array = np.where(rng.random(60) < 0.8, rng.uniform(-0.08, 0.08, 60), 0.4)
    sides, commands, t, y = _deadband_drive(near_zero, 0.03)
    est = fit_deadband(sides, commands, t, y, 0.02)
    assert est.identifiable and est.covers(0.03) and est.half_width <= 0.01, est
    cruise: Array = rng.choice([0.3, 0.5, 0.7, -0.4], size=60)
    sides, commands, t, y = _deadband_drive(cruise, 0.03)
    est = fit_deadband(sides, commands, t, y, 0.02)
    assert not est.identifiable and "flat" in est.why, est


def test_the_round_trip_brackets_the_two_way_delay() -> None:
    period, delay = 0.01, 0.0343  # [s]
    sent = np.arange(0, 10, period)
    counters = np.arange(sent.size) % 16
    status_t = np.arange(0.05, 9.9, 0.1) + 0.0007 * np.arange(99)  # drifting phase
    applied = [int(np.searchsorted(sent, ts - delay, side="right")) - 1 for ts in status_t]
    trip = round_trip(sent, counters, status_t, counters[applied], 16)
    assert trip is not None and trip.low <= delay <= trip.high and trip.high - trip.low <= period + 1e-9


def test_the_age_takes_the_chassis_hold_time_out_of_the_round_trip() -> None:
    """Eq. (D19) on a chassis that takes commands in on its 10 ms tick after a jittered way out and
    sends each Status a jittered way back: the median is the mean way out + back (the hold time gone,
    which the echo alone only brackets to a command period); a wrong age is dropped by the bracket
    check; ages not known (an older log) give no estimate."""
    rng = np.random.default_rng(5)
    period, out, back = 0.01, 0.0245, 0.013  # [s] mean ways out and back
    sent = np.arange(0, 20, period)
    counters = np.arange(sent.size) % 16
    arrive = sent + out + rng.uniform(-0.002, 0.002, sent.size)
    taken = np.ceil(arrive / 0.01) * 0.01  # the chassis' tick after the frame arrived
    sigma = np.sort(rng.uniform(0.1, 19.9, 200))  # Status send times on the chassis
    n = np.searchsorted(taken, sigma, side="right") - 1  # the last command taken in
    age = np.round((sigma - taken[n]) * 1e3) * 1e-3  # 1 ms resolution
    t_arrival = sigma + back + rng.uniform(-0.002, 0.002, sigma.size)
    wait = taken[n] - arrive[n]  # the chassis' wait before taking the frame in: part of (D19)'s F
    truth = float(np.median(t_arrival - sent[n] - (sigma - taken[n])))
    trip = age_round_trip(sent, counters, t_arrival, counters[n], age, 16)
    assert trip is not None and trip.samples == sigma.size and trip.dropped == 0
    assert trip.median == pytest.approx(truth, abs=0.0006)
    assert trip.low <= trip.median <= trip.high and trip.high - trip.low < 0.003
    assert trip.median == pytest.approx(out + back + float(np.mean(wait)), abs=0.002)
    wrong = age.copy()
    wrong[::10] += 0.05  # another command's age: more than the next command's spacing
    bad = age_round_trip(sent, counters, t_arrival, counters[n], wrong, 16)
    assert bad is not None and bad.dropped == len(wrong[::10]) and bad.samples == sigma.size - bad.dropped
    assert age_round_trip(sent, counters, t_arrival, counters[n], np.full(sigma.size, np.nan), 16) is None


@pytest.mark.parametrize(
    ("name", "truth", "tolerance"),
    [
        ("motor_time_constant", TRUTH["motor_time_constant"], 0.1 * TRUTH["motor_time_constant"]),
        ("latency", HOST_SEEN, 0.005),
        ("telemetry_latency", TRUTH["telemetry_latency"], 0.005),
        ("track_width_factor", TRUTH["track_width_factor"], 0.1 * TRUTH["track_width_factor"]),
        ("icr_offset", TRUTH["icr_offset"], 0.1 * TRUTH["icr_offset"]),
        ("gyro_scale", GYRO_SCALE, 0.1 * GYRO_SCALE),
        ("gyro_bias", 0.002, 0.0005),
        ("left.gain", 1.0, 0.02),
    ],
)
def test_known_parameters_are_found_within_tolerance_and_covered(
    known: Known, name: str, truth: float, tolerance: float
) -> None:
    e = known.estimate(name)
    assert e["identifiable"], e["why"]
    assert abs(e["value"] - truth) <= tolerance, (e["value"], truth)
    assert e["low"] <= truth <= e["high"], (e["low"], e["high"], truth)


def test_the_round_trip_and_validation_are_reported(known: Known) -> None:
    trip = known.report["round_trip"]
    assert trip["low"] <= HOST_SEEN <= trip["high"]
    vaf = {name: v["vaf_percent"] for name, v in known.report["validation"].items()}
    assert vaf["v_left"] > 95 and vaf["v_right"] > 95 and vaf["yaw_rate"] > 95
    assert known.report["fit_window"][1] == known.report["validation_window"][0]
    assert not known.estimate("lateral_slip")["identifiable"]  # every turn at one speed
    # the chassis' command age logged in /chassis/status: (D19) is the two-way delay itself on this
    # simulated clock (no host compute, no jitter), to the age's 0.5 ms rounding, and agrees with the fit
    age = known.report["age_round_trip"]
    assert age["samples"] > 100 and age["dropped"] == 0
    assert age["median"] == pytest.approx(HOST_SEEN, abs=0.0005)
    assert age["low"] - 0.0005 <= HOST_SEEN <= age["high"] + 0.0005
    assert age["intervals_overlap"] and abs(age["latency_minus_round_trip"]) < 0.002


def test_the_chassis_file_loads_in_the_emulator_as_identified(known: Known) -> None:
    chassis = with_chassis_file(EmulatorConfig(), known.chassis_file).chassis
    assert chassis.track_width_factor == pytest.approx(
        known.estimate("track_width_factor")["value"], rel=1e-5
    )
    # the host-seen delay split: the telemetry's return apart, the rest the command's way out
    telemetry = known.estimate("telemetry_latency")["value"]
    assert chassis.telemetry_latency == pytest.approx(telemetry, abs=1e-6)
    assert chassis.command_latency == pytest.approx(known.estimate("latency")["value"] - telemetry, abs=1e-6)
    assert chassis.command_latency == pytest.approx(TRUTH["command_latency"], abs=0.005)
    assert chassis.drive("left").time_constant == pytest.approx(TRUTH["motor_time_constant"], rel=0.1)
    assert "# lateral_slip: not identified" in known.chassis_file.read_text()


def test_a_truncated_log_is_identified_up_to_the_cut(known: Known, tmp_path: Path) -> None:
    data = known.log.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * 0.6)])
    session = read_session(cut)
    assert session.truncated
    result = identify(read_session_data(session))
    assert any("truncated" in n for n in result.notes)
    assert result.validation_window[1] < known.report["validation_window"][1] * 0.7
    lag = result.estimate("motor_time_constant")
    assert lag.identifiable and lag.covers(TRUTH["motor_time_constant"])


def straight_line_data(duration: float = 20.0, v: float = 0.6) -> SessionData:
    """The emulator driven open loop along a straight line at one speed (a command every 10 ms
    after a step from rest), its telemetry and NMEA collected as the host would receive them."""
    world = World(EmulatorConfig())
    world.receive(Control(ControlAction.ENABLE))
    cmd_t, odo, imu, chunks = [], [], [], []
    for k in range(round(duration / 0.01)):
        world.receive(DriveCommand(v if k >= 50 else 0.0, 0.0), counter=k & 0xF)
        cmd_t.append(world.t)
        for _ in range(10):
            world.step(0.001)
            for out in world.outputs():
                if isinstance(out, bytes):
                    chunks.append((world.t, out))
                elif isinstance(out, WheelOdometry):
                    odo.append((world.t, out.v_left, out.v_right))
                elif isinstance(out, Imu):
                    imu.append((world.t, out.yaw_rate))
    o, i = np.array(odo), np.array(imu)
    n = len(cmd_t)
    data = SessionData(
        track_width=0.6,
        cmd_t=np.array(cmd_t),
        cmd_v=np.where(np.arange(n) >= 50, v, 0.0),
        cmd_w=np.zeros(n),
        odo_t=o[:, 0],
        v_left=o[:, 1],
        v_right=o[:, 2],
        imu_t=i[:, 0],
        yaw_rate=i[:, 1],
    )
    parse_gnss(chunks, data)
    return data


def test_a_straight_line_at_one_speed_names_the_turn_parameters_unidentifiable() -> None:
    result = identify(straight_line_data())
    for name in ("track_width_factor", "gyro_scale", "icr_offset", "lateral_slip"):
        e = result.estimate(name)
        assert not e.identifiable and "no turns" in e.why, name
    lines = [line for line in table(result) if line.startswith("track_width_factor")]
    assert lines and "unidentifiable" in lines[0]
    assert result.estimate("motor_time_constant").covers(0.08)  # the start from rest still shows the lag


def test_a_simulate_log_says_what_is_missing(tmp_path: Path) -> None:
    done = cli("simulate", "configs/ci_short.toml", "--duration", "2", "--out", str(tmp_path))
    assert done.returncode == 0, done.stderr
    log = next(tmp_path.rglob("*.mcap"))
    done = cli("identify", str(log))
    assert done.returncode == 2 and done.stdout == ""
    assert done.stderr.count("\n") == 1 and "missing /chassis/odometry" in done.stderr
    assert "orchard-hil simulate" in done.stderr


@pytest.mark.parametrize("content", [None, b"not an mcap file at all"])
def test_unusable_input_is_one_line_exit_2(tmp_path: Path, content: bytes | None) -> None:
    path = tmp_path / "x.mcap"
    if content is not None:
        path.write_bytes(content)
    out = tmp_path / "out.toml"
    done = cli("identify", str(path), "--out", str(out))
    assert done.returncode == 2 and done.stderr.startswith("error: ") and done.stderr.count("\n") == 1
    assert not out.exists()

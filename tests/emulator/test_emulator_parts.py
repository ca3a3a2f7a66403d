"""The config file, the pacing, the wire faults, the stall coalescing and the truth file."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.exceptions import EndOfFile
from mcap.reader import make_reader
from mcap.records import Channel, Message
from mcap.stream_reader import StreamReader

from emulator.config import EmulatorConfig, FaultConfig, load_emulator_config
from emulator.faults import DelayLine, WireFaults
from emulator.firmware import Schedule
from emulator.pacing import Pacer
from emulator.server import coalesce
from emulator.truth import TruthRecorder
from emulator.world import World
from protocols import messages as wire
from protocols.configfile import ConfigError
from protocols.messages import (
    ChassisMode,
    Control,
    ControlAction,
    DriveCommand,
    FaultBits,
    Heartbeat,
    Imu,
    Status,
    Version,
    WheelOdometry,
)

CONFIGS = Path(__file__).resolve().parents[2] / "configs"


def test_shipped_config_states_exactly_the_defaults() -> None:
    assert load_emulator_config(CONFIGS / "emulator.toml") == EmulatorConfig()


@pytest.mark.parametrize("path", sorted(CONFIGS.glob("*.toml")), ids=lambda p: p.name)
def test_every_shipped_scenario_has_a_valid_emulator_table(path: Path) -> None:
    assert isinstance(load_emulator_config(path), EmulatorConfig)


def test_a_scenario_without_an_emulator_table_gets_the_defaults(tmp_path: Path) -> None:
    scenario = tmp_path / "scenario.toml"
    scenario.write_text("[controller]\nk = 3\n\n[emulator.disturbance]\namplitude = 0.5\n")
    config = load_emulator_config(scenario)
    assert config.disturbance.amplitude == 0.5 and config.chassis == EmulatorConfig().chassis


@pytest.mark.parametrize(
    "text, message",
    [
        ("[emulator.chassis]\ntrack_widht = 0.5\n", "emulator.chassis.track_widht: unknown key"),
        ("[emulator.faults]\nreboot_at = -1\n", "emulator.faults.reboot_at: must be >= 0 [s], got -1"),
        ('[emulator.gnss]\nutc_start = "yesterday"\n', "emulator.gnss.utc_start: not an ISO 8601 date-time"),
        ("[emulator.server]\ntick_rate = 100\n", "emulator.server.tick_rate: must be >= 500 [Hz], got 100"),
    ],
)
def test_bad_values_are_one_line_naming_the_key(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ConfigError) as err:
        load_emulator_config(path)
    assert str(err.value).startswith(message) and "\n" not in str(err.value)


class FakeClock:
    """A simulated clock: sleep advances it; ``stall_at`` adds one long stall."""

    def __init__(self, stall_at: float, stall: float) -> None:
        self.now = 100.0
        self._stall_at, self._stall = 100.0 + stall_at, stall

    def __call__(self) -> float:
        return self.now

    def sleep(self, dt: float) -> None:
        self.now += dt + 0.0001  # every wake-up 0.1 ms late
        if self._stall and self.now >= self._stall_at:
            self.now += self._stall
            self._stall = 0.0


def test_pacer_keeps_absolute_deadlines_and_skips_after_a_stall_without_bursting() -> None:
    clock = FakeClock(stall_at=1.0, stall=0.2)
    pacer = Pacer(500.0, clock=clock, sleep=clock.sleep)
    wakes = [pacer.wait() for _ in range(1500)]
    stats = pacer.stats
    assert stats.stalls == 1 and stats.skipped == 100  # 0.2 s of 2 ms ticks not run
    gaps = np.diff(wakes)
    assert gaps.min() > 0.0019  # no two ticks back to back: the missed ones are skipped
    assert wakes[-1] - wakes[0] == pytest.approx(
        1599 * 0.002, abs=0.003
    )  # no drift: late wakes do not add up


def test_coalesce_keeps_the_newest_of_each_telemetry_kind_and_every_version() -> None:
    v = Version(1, 0, 7)
    idle = Status(ChassisMode.IDLE, FaultBits(0), 24.0, 0)
    outputs: list[wire.Message | bytes] = [
        WheelOdometry(0.1, 0.1),
        Imu(0.0, 0.0, 0.0),
        v,
        b"gnss1",
        WheelOdometry(0.2, 0.2),
        idle,
        b"gnss2",
        v,
        Imu(1.0, 0.0, 0.0),
    ]
    kept, left_out = coalesce(outputs)
    assert kept == [v, WheelOdometry(0.2, 0.2), idle, b"gnss2", v, Imu(1.0, 0.0, 0.0)]
    assert left_out == 3


def test_a_stall_step_coalesces_to_one_of_each_kind() -> None:
    world = World(EmulatorConfig())
    world.step(0.3)  # a 300 ms stall integrated at once
    kept, left_out = coalesce(world.outputs())
    assert sorted(type(k).__name__ for k in kept) == ["Imu", "Status", "Version", "WheelOdometry", "bytes"]
    assert left_out == 2 * 29 + 2 + 2


def test_wire_faults_drop_at_the_configured_rate_and_are_seeded() -> None:
    faults = WireFaults(FaultConfig(drop_probability=0.2), np.random.default_rng(1))
    passed = sum(faults.passes(1.0) for _ in range(10_000))
    assert passed == pytest.approx(8000, abs=200) and faults.counts["dropped"] == 10_000 - passed
    again = WireFaults(FaultConfig(drop_probability=0.2), np.random.default_rng(1))
    assert sum(again.passes(1.0) for _ in range(10_000)) == passed


def test_disconnect_window_drops_everything_inside_it_only() -> None:
    faults = WireFaults(FaultConfig(disconnect=(2.0, 3.0)), np.random.default_rng(0))
    assert [faults.passes(t) for t in (1.9, 2.0, 2.5, 3.0, 3.1)] == [True, False, False, False, True]


@given(data=st.binary(min_size=1, max_size=64), seed=st.integers(0, 1000))
def test_corruption_flips_one_bit_per_byte_hit(data: bytes, seed: int) -> None:
    faults = WireFaults(FaultConfig(corrupt_rate=0.3), np.random.default_rng(seed))
    damaged = faults.corrupt(data)
    assert len(damaged) == len(data)
    for a, b in zip(data, damaged):
        assert bin(a ^ b).count("1") in (0, 1)
    assert faults.counts["corrupted"] == (damaged != data)


def test_delay_line_releases_in_order_when_due() -> None:
    line: DelayLine[str] = DelayLine()
    line.push(1.0, "a")
    line.push(0.5, "b")
    line.push(1.0, "c")
    assert line.pop_due(0.4) == [] and line.pop_due(0.5) == ["b"]
    assert line.pop_due(2.0) == ["a", "c"] and len(line) == 0


def test_truth_file_reads_back_and_survives_a_missing_close(tmp_path: Path) -> None:
    path = tmp_path / "truth.mcap"
    world = World(EmulatorConfig())
    recorder = TruthRecorder(path, metadata={"seed": "0"}, flush_interval=0.5)
    for k in range(300):
        world.step(0.01)
        recorder.record(k * 10_000_000, world.truth)
    # not closed: as after a kill -9, everything flushed up to the last interval is readable
    recovered, channels = 0, {}
    with path.open("rb") as fh, pytest.raises(EndOfFile):  # no footer: the file is cut short
        for record in StreamReader(fh).records:
            if isinstance(record, Channel):
                channels[record.id] = record.topic
            elif isinstance(record, Message):
                recovered += channels[record.channel_id] == "/truth"
    assert 250 <= recovered < 300
    recorder.close()
    with path.open("rb") as fh:
        reader = make_reader(fh)
        messages = [(ch.topic, json.loads(m.data)) for _, ch, m in reader.iter_messages()]
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
        assert metadata["emulator"] == {"seed": "0"} and set(metadata["clock"]) == {
            "monotonic_t0_ns",
            "unix_t0_ns",
        }
    truth = [p for topic, p in messages if topic == "/truth"]
    poses = [p for topic, p in messages if topic == "/truth/pose"]
    assert len(truth) == len(poses) == 300
    assert set(truth[0]) == {
        "t",
        "x",
        "y",
        "theta",
        "v_left",
        "v_right",
        "v",
        "w",
        "disturbance",
        "t_mono_ns",
    }
    assert [p["t_mono_ns"] for p in truth[:2]] == [0, 10_000_000]
    assert poses[-1]["pose"]["orientation"]["w"] == pytest.approx(1.0)


@given(
    steps=st.lists(st.floats(0.0001, 0.05), min_size=1, max_size=200),
    rate=st.sampled_from([10.0, 100.0, 250.0]),
)
def test_schedule_fires_once_per_period_however_the_clock_is_stepped(steps: list[float], rate: float) -> None:
    schedule = Schedule(rate)
    t, times = 0.0, []
    for dt in steps:
        t += dt
        times += schedule.due(t)
    assert len(times) == math.floor(t * rate + 1e-9)
    assert times == pytest.approx([k / rate for k in range(1, len(times) + 1)])


host_messages = st.one_of(
    st.builds(
        DriveCommand,
        st.floats(allow_nan=True, allow_infinity=True, width=32),
        st.floats(allow_nan=True, allow_infinity=True, width=32),
    ),
    st.builds(Control, st.sampled_from(list(ControlAction))),
    st.builds(Heartbeat, st.integers(0, 255)),
)


@settings(max_examples=40)
@given(script=st.lists(st.tuples(host_messages, st.floats(0.0, 0.1), st.booleans()), max_size=40))
def test_no_host_message_sequence_drives_the_wheels_past_the_chassis_limits(script) -> None:
    config = EmulatorConfig()
    world = World(config)
    for message, dt, fresh in script:
        world.receive(message, counter=3, fresh=fresh)
        world.step(dt)
        truth = world.truth
        assert max(abs(truth.v_left), abs(truth.v_right)) <= config.chassis.max_wheel_speed + 1e-9
        assert all(math.isfinite(v) for v in (truth.x, truth.y, truth.theta, truth.v, truth.w))
    # no more commands: the watchdog (or the mode) brings the wheels to rest within its timeout,
    # the setpoint ramp from the fastest wheel and the motor lag (well within 2 s)
    world.step(2.0)
    assert world.firmware.mode != ChassisMode.ENABLED
    assert max(abs(world.truth.v_left), abs(world.truth.v_right)) < 1e-3

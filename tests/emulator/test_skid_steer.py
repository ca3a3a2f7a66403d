"""The ICR skid-steer model (docs/CHASSIS_MODEL.md Eq. (C1)-(C8)), the delays inside the World, the
chassis files, and the defaults reproducing the unicycle bit for bit."""

from __future__ import annotations

import dataclasses
import hashlib
import math
import struct
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from emulator import physics
from emulator.config import (
    ChassisConfig,
    DisturbanceConfig,
    EmulatorConfig,
    ImuConfig,
    SideConfig,
    TerrainConfig,
    load_chassis_file,
    load_emulator_config,
    with_chassis_file,
)
from emulator.world import World
from protocols.configfile import ConfigError
from protocols.messages import (
    Control,
    ControlAction,
    DriveCommand,
    Imu,
    Message,
    Status,
    Version,
    WheelOdometry,
)

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
DT = 0.001  # [s]
IDEAL = ChassisConfig(motor_time_constant=1e-6, max_wheel_speed=100.0, max_wheel_accel=1e9)


def drive(config: ChassisConfig, left: float, right: float, duration: float) -> physics.ChassisState:
    """The state after ``duration`` [s] with the wheels at (left, right) [m/s] from the origin."""
    state = physics.ChassisState(0.0, 0.0, 0.0, left, right)
    for _ in range(round(duration / DT)):
        state, _ = physics.step(state, left, right, 0.0, DT, config)
    return state


@settings(max_examples=40)
@given(v=st.floats(-1.5, 1.5), chi=st.floats(1.0, 2.0), x_icr=st.floats(-0.3, 0.3), slip=st.floats(0, 0.1))
def test_a_straight_line_is_unaffected_by_the_skid_terms(
    v: float, chi: float, x_icr: float, slip: float
) -> None:
    skid = dataclasses.replace(IDEAL, track_width_factor=chi, icr_offset=x_icr, lateral_slip=slip)
    assert drive(skid, v, v, 0.5) == drive(IDEAL, v, v, 0.5)


@settings(max_examples=40)
@given(rate=st.floats(-1.5, 1.5).filter(lambda r: abs(r) > 0.05), chi=st.floats(1.0, 2.0))
def test_a_spin_turns_at_the_wheel_difference_over_chi_l(rate: float, chi: float) -> None:
    config = dataclasses.replace(IDEAL, track_width_factor=chi)
    half = 0.5 * rate * config.track_width  # wheels at -+half: (v_r - v_l) / L = rate
    end = drive(config, -half, half, 0.5)
    assert end.theta == pytest.approx(physics.wrap_angle(rate * 0.5 / chi), abs=1e-9)
    assert math.hypot(end.x, end.y) < 1e-9  # no offset: the spin stays in place


def test_an_icr_offset_makes_the_reference_point_circle_the_icr() -> None:
    x_icr = 0.1  # [m] ICR ahead: spinning left, the reference point swings right about it
    config = dataclasses.replace(IDEAL, icr_offset=x_icr)
    end = drive(config, -0.3, 0.3, 3.0)  # w = 0.6 / 0.6 = 1 rad/s for 3 s
    assert end.theta == pytest.approx(3.0, abs=1e-9)
    # about the ICR fixed at (x_icr, 0): p = icr + R(theta) (-x_icr, 0)
    assert (end.x, end.y) == pytest.approx((x_icr - x_icr * math.cos(3.0), -x_icr * math.sin(3.0)), abs=1e-9)


def test_lateral_slip_pushes_a_turn_outward_by_its_centripetal_term() -> None:
    v, w, k = 0.6, 0.5, 0.05  # [m/s], [rad/s], [s]
    left, right = physics.wheel_speeds(v, w, 0.6)
    assert physics.icr_body_velocity(
        left, right, dataclasses.replace(IDEAL, lateral_slip=k)
    ) == pytest.approx((v, -k * v * w, w))


def test_deadband_and_gain_shape_the_target() -> None:
    side = dataclasses.replace(IDEAL, deadband=0.05, gain=0.9).drive("left")
    assert physics.drive_target(0.049, side) == 0.0 and physics.drive_target(-0.049, side) == 0.0
    assert physics.drive_target(0.5, side) == pytest.approx(0.45)


def test_a_side_table_overrides_only_its_side() -> None:
    config = ChassisConfig(motor_time_constant=0.1, left=SideConfig(motor_time_constant=0.2, gain=0.95))
    assert config.drive("left").time_constant == 0.2 and config.drive("left").gain == 0.95
    assert config.drive("right").time_constant == 0.1 and config.drive("right").gain == 1.0


@given(steps=st.lists(st.floats(1e-4, 0.01), min_size=1, max_size=60), delay=st.floats(0.0, 0.05))
def test_dead_time_line_returns_the_value_of_delay_ago(steps: list[float], delay: float) -> None:
    line = physics.DeadTime(delay)
    history: list[tuple[float, float]] = []
    t = 0.0
    for k, h in enumerate(steps):
        t += h
        line.push(t, float(k))
        history.append((t, float(k)))
        held = [v for (ti, v) in history if ti <= t - delay + 1e-9]
        assert line.value_at(t) == (held[-1] if held else 0.0)


def test_roughness_has_its_stated_rms_and_corner_frequency() -> None:
    rng = np.random.default_rng(1)
    rms, f_c, h = 0.05, 2.0, 0.001
    x, xs = 0.0, np.empty(200_000)
    for k, n in enumerate(rng.standard_normal(xs.size)):
        x = physics.roughness_step(x, rms, f_c, h, float(n))
        xs[k] = x
    assert xs.std() == pytest.approx(rms, rel=0.1)
    lag = round(1.0 / (2 * math.pi * f_c) / h)  # one time constant: autocorrelation e^-1
    r = np.corrcoef(xs[:-lag], xs[lag:])[0, 1]
    assert r == pytest.approx(math.exp(-1.0), abs=0.05)


# ---- the World: delays on its clock, defaults bit for bit ----------------------------------------


def world_run(
    config: EmulatorConfig, duration: float = 2.0
) -> tuple[list[tuple[float, float]], list[tuple[float, Message]]]:
    """Enable, then a speed step at t = 0.5 s; per 1 ms the true left wheel speed, and every output."""
    world = World(config)
    world.receive(Control(ControlAction.ENABLE))
    wheel: list[tuple[float, float]] = []
    outputs: list[tuple[float, Message]] = []
    for k in range(round(duration / DT)):
        if k % 10 == 0:
            world.receive(DriveCommand(0.0 if k < 500 else 0.8, 0.0), counter=(k // 10) & 0xF)
        world.step(DT)
        wheel.append((round(world.t, 6), world.truth.v_left))
        outputs.extend((round(world.t, 6), out) for out in world.outputs() if not isinstance(out, bytes))
    return wheel, outputs


def first_motion(wheel: list[tuple[float, float]]) -> float:
    return next(t for t, v in wheel if v > 0.0)


@pytest.mark.parametrize("field", ["dead_time", "command_latency"])
@pytest.mark.parametrize("delay", [0.02, 0.05])
def test_a_pure_delay_shifts_the_wheel_response_by_exactly_its_value(field: str, delay: float) -> None:
    base, _ = world_run(EmulatorConfig())
    chassis = {
        "dead_time": ChassisConfig(dead_time=delay),
        "command_latency": ChassisConfig(command_latency=delay),
    }
    late, _ = world_run(EmulatorConfig(chassis=chassis[field]))
    shift = round(delay / DT)
    assert first_motion(late) == pytest.approx(first_motion(base) + delay, abs=1e-9)
    assert [v for _, v in late[shift:]] == pytest.approx([v for _, v in base[:-shift]], abs=1e-12)


def test_telemetry_latency_delivers_the_same_telemetry_that_much_later() -> None:
    delay = 0.03
    _, base = world_run(EmulatorConfig())
    _, late = world_run(EmulatorConfig(chassis=ChassisConfig(telemetry_latency=delay)))
    kinds = (WheelOdometry, Imu, Status)
    base_t = [(t, m) for t, m in base if isinstance(m, kinds)]
    late_t = [(t, m) for t, m in late if isinstance(m, kinds)]
    assert [m for _, m in late_t] == [m for _, m in base_t[: len(late_t)]]
    assert len(late_t) >= len(base_t) - 10
    assert all(tl == pytest.approx(tb + delay, abs=1e-9) for (tl, _), (tb, _) in zip(late_t, base_t))


def test_gyro_scale_scales_the_measured_rate() -> None:
    def gyro(scale: float) -> list[float]:
        config = EmulatorConfig(imu=ImuConfig(yaw_rate_scale=scale, yaw_rate_noise=0.0, yaw_rate_bias=0.0))
        world = World(config)
        world.receive(Control(ControlAction.ENABLE))
        out = []
        for k in range(100):
            world.receive(DriveCommand(0.0, 1.0), counter=k & 0xF)
            world.step(0.01)
            out += [m.yaw_rate for m in world.outputs() if isinstance(m, Imu)]
        return out

    assert gyro(1.1)[50:] == pytest.approx([1.1 * r for r in gyro(1.0)[50:]], rel=1e-12)


def test_terrain_off_draws_nothing_and_on_changes_the_truth_only_where_stated() -> None:
    base, base_out = world_run(EmulatorConfig())
    rough, rough_out = world_run(EmulatorConfig(terrain=TerrainConfig(yaw_rate_rms=0.05, speed_rms=0.02)))
    assert rough == base  # the wheels (and so the encoders) do not see the ground's disturbance
    odo = [m for _, m in base_out if isinstance(m, WheelOdometry)]
    assert odo == [m for _, m in rough_out if isinstance(m, WheelOdometry)]
    imu = [m.yaw_rate for _, m in base_out if isinstance(m, Imu)]
    assert imu != [m.yaw_rate for _, m in rough_out if isinstance(m, Imu)]  # the gyro does


def _as_protocol_1_1(out: object) -> bytes:
    """An output as the digest saw it before protocol 1.2 (its Status had no command_age, its Version
    said 1.1 with 1.1's fingerprint), so the digest still compares with the older emulator's."""
    if isinstance(out, bytes):
        return out
    if isinstance(out, Status):
        return (
            f"Status(mode={out.mode!r}, faults={out.faults!r}, battery_voltage={out.battery_voltage!r}, "
            f"last_command_counter={out.last_command_counter!r})"
        ).encode()
    if isinstance(out, Version):
        return repr(Version(out.major, 1, 0x4D4E393C)).encode()
    return repr(out).encode()


def seeded_digest(config: EmulatorConfig) -> str:
    world = World(config)
    h = hashlib.sha256()
    world.receive(Control(ControlAction.ENABLE))
    for k in range(500):
        t = k * 0.01
        world.receive(DriveCommand(0.8 * math.sin(0.7 * t), 0.9 * math.cos(1.3 * t)), counter=k & 0xF)
        world.step(0.01)
        for out in world.outputs():
            h.update(_as_protocol_1_1(out))
        tr = world.truth
        h.update(
            struct.pack("<9d", tr.t, tr.x, tr.y, tr.theta, tr.v_left, tr.v_right, tr.v, tr.w, tr.disturbance)
        )
    return h.hexdigest()


#: the digest of this run computed with the emulator before the skid-steer model existed (commit
#: 0b0a63c): every output byte and truth value of a seeded 5 s drive with noise and Eq. (12)'s d(t)
UNICYCLE_DIGEST = "7084c54e795b67fec77b7d15127c9f78ddf26367f9c57f41e436dd8c47294fd1"


def test_defaults_reproduce_the_unicycle_emulator_bit_for_bit() -> None:
    config = EmulatorConfig(seed=7, disturbance=DisturbanceConfig(amplitude=0.3, start=1.0, end=3.0))
    assert seeded_digest(config) == UNICYCLE_DIGEST
    skid = dataclasses.replace(config, chassis=ChassisConfig(track_width_factor=1.3))
    assert seeded_digest(skid) != UNICYCLE_DIGEST  # the digest does see the chassis


# ---- chassis files --------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["chassis_light.toml", "chassis_heavy.toml"])
def test_presets_load_and_overlay_only_their_keys(name: str) -> None:
    scenario = load_emulator_config(CONFIGS / "ci_short.toml")
    config = with_chassis_file(scenario, CONFIGS / name)
    assert config.gnss == scenario.gnss and config.firmware == scenario.firmware
    assert config.chassis != scenario.chassis


def test_the_heavy_preset_is_the_one_the_studies_assume() -> None:
    c = with_chassis_file(EmulatorConfig(), CONFIGS / "chassis_heavy.toml").chassis
    assert c.motor_time_constant == 0.12 and c.command_latency == 0.03
    assert 1.3 <= c.track_width_factor <= 1.5 and 0.01 <= c.icr_offset <= 0.1


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (
            "[emulator.chassis]\ntrack_width_factor = 9\n",
            "emulator.chassis.track_width_factor: must be in [0.5, 5]",
        ),
        ("[emulator.chassis.left]\ngain = -1\n", "emulator.chassis.left.gain: must be in [0.2, 5]"),
        ("[emulator.gnss]\nrate = 5\n", "not a chassis file"),
        ("[emulator.chassis]\n[emulator.gnss]\nrate = 5\n", "found emulator.gnss"),
        ("[controller]\n", "found [controller]"),
        ("[emulator.chassis]\nicr = 0.1\n", "emulator.chassis.icr: unknown key"),
    ],
)
def test_a_bad_chassis_file_is_one_line(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "chassis.toml"
    path.write_text(text)
    with pytest.raises(ConfigError) as err:
        with_chassis_file(EmulatorConfig(), path)
    assert message in str(err.value) and "\n" not in str(err.value)
    if "emulator.chassis." in message:
        with pytest.raises(ConfigError):
            load_chassis_file(path)


def _run(*args: str) -> tuple[int, str]:
    import subprocess
    import sys

    done = subprocess.run([sys.executable, *args], capture_output=True, text=True, timeout=60)
    return done.returncode, done.stderr


def test_the_emulator_and_emulate_take_a_chassis_file_and_refuse_a_bad_one_in_one_line(
    tmp_path: Path,
) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("[emulator.chassis]\nmotor_time_constant = -1\n")
    code, err = _run("-m", "emulator", "--chassis", str(bad), "--duration", "0.1")
    assert code == 2 and err.count("\n") == 1
    assert err.startswith("error: ") and "emulator.chassis.motor_time_constant: must be > 0" in err
    code, err = _run(
        "-m", "orchard_hil", "emulate", "--chassis", str(tmp_path / "none.toml"), "--duration", "0.1"
    )
    assert (code, err) == (2, f"error: {tmp_path / 'none.toml'}: no such chassis file\n")
    code, err = _run("-m", "emulator", "--chassis", str(CONFIGS / "chassis_heavy.toml"), "--duration", "0.2")
    assert code == 0, err

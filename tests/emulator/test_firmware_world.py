"""The firmware state machine and telemetry, on the World's own simulated clock (no wall clock)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from emulator.config import EmulatorConfig, FaultConfig, FirmwareConfig
from emulator.world import World
from protocols.codec import version_message
from protocols.messages import (
    ChassisMode,
    Control,
    ControlAction,
    DriveCommand,
    FaultBits,
    Imu,
    Status,
    Version,
    WheelOdometry,
)

STEP = 0.001  # [s] the test's stepping of the simulated clock
CONFIG = EmulatorConfig()


def enabled_world(config: EmulatorConfig = CONFIG) -> World:
    world = World(config)
    world.receive(Control(ControlAction.ENABLE))
    return world


def drive(world: World, v: float, w: float, duration: float, every: float = 0.02) -> list:
    """Send (v, w) every ``every`` [s] for ``duration`` [s]; the outputs in that time."""
    outputs: list = []
    next_send = world.t
    end = world.t + duration
    counter = 0
    while world.t < end - 1e-9:
        if world.t >= next_send - 1e-9:
            counter = (counter + 1) % 16
            world.receive(DriveCommand(v, w), counter=counter)
            next_send += every
        world.step(STEP)
        outputs += world.outputs()
    return outputs


def idle(world: World, duration: float) -> list:
    outputs: list = []
    for _ in range(round(duration / STEP)):
        world.step(STEP)
        outputs += world.outputs()
    return outputs


def speed(world: World) -> float:
    return max(abs(world.truth.v_left), abs(world.truth.v_right))


def test_watchdog_stops_the_wheels_and_latches_the_fault() -> None:
    world = enabled_world()
    drive(world, 1.0, 0.0, 2.0)
    assert world.truth.v == pytest.approx(1.0, abs=1e-3)
    t_last = world.t - 0.02 + STEP  # the last command was sent one period before the end, rounded
    fw = CONFIG.firmware
    # still driving just before the timeout
    idle(world, fw.watchdog_timeout - 0.03)
    assert world.truth.v == pytest.approx(1.0, abs=1e-3)
    assert world.firmware.mode == ChassisMode.ENABLED
    # tripped at the timeout: FAULT, WATCHDOG latched, then ramped to zero
    idle(world, 0.05)
    assert world.firmware.mode == ChassisMode.FAULT
    assert world.firmware.faults & FaultBits.WATCHDOG
    ramp = 1.0 / fw.stop_decel  # [s] setpoint ramp from 1 m/s
    lag = 5 * CONFIG.chassis.motor_time_constant  # [s] the speed loop settles within 5 tau
    idle(world, t_last + fw.watchdog_timeout + ramp + lag - world.t)
    assert speed(world) < 0.01
    idle(world, 0.5)
    assert speed(world) < 1e-4
    # drive commands are not acted on in FAULT
    drive(world, 1.0, 0.0, 0.2)
    assert speed(world) < 1e-4 and world.firmware.counts["not_enabled"] > 0


def test_watchdog_fault_is_cleared_by_a_control_message() -> None:
    world = enabled_world()
    drive(world, 0.5, 0.0, 0.5)
    idle(world, 0.5)
    assert world.firmware.faults & FaultBits.WATCHDOG
    world.receive(Control(ControlAction.CLEAR_FAULTS))
    assert world.firmware.mode == ChassisMode.IDLE and world.firmware.faults == FaultBits.NONE
    world.receive(Control(ControlAction.ENABLE))
    drive(world, 0.5, 0.0, 1.0)
    assert world.truth.v == pytest.approx(0.5, abs=1e-3)


@pytest.mark.parametrize("gap, trips", [(0.24, False), (0.26, True)])
def test_watchdog_timeout_is_exact_on_the_simulated_clock(gap: float, trips: bool) -> None:
    world = enabled_world()
    drive(world, 0.3, 0.0, 2.0, every=gap)
    assert bool(world.firmware.faults & FaultBits.WATCHDOG) is trips


def test_estop_stops_at_once_and_holds_until_cleared() -> None:
    world = enabled_world()
    drive(world, 1.0, 0.5, 1.0)
    world.receive(Control(ControlAction.ESTOP))
    world.step(STEP)
    assert speed(world) == 0.0
    assert world.firmware.mode == ChassisMode.ESTOP and world.firmware.faults & FaultBits.ESTOP
    world.receive(Control(ControlAction.ENABLE))  # refused: e-stop is left only by CLEAR_FAULTS
    drive(world, 1.0, 0.0, 0.2)
    assert speed(world) == 0.0 and world.firmware.mode == ChassisMode.ESTOP
    world.receive(Control(ControlAction.CLEAR_FAULTS))
    world.receive(Control(ControlAction.ENABLE))
    drive(world, 0.4, 0.0, 1.0)
    assert world.truth.v == pytest.approx(0.4, abs=1e-3)


def test_disable_ramps_to_zero_without_a_fault() -> None:
    world = enabled_world()
    drive(world, 0.8, 0.0, 1.0)
    world.receive(Control(ControlAction.DISABLE))
    idle(world, 1.0)
    assert speed(world) < 1e-3
    assert world.firmware.mode == ChassisMode.IDLE and world.firmware.faults == FaultBits.NONE


def test_chassis_limits_clamp_commands_and_keep_the_radius() -> None:
    world = enabled_world()
    fw = CONFIG.firmware
    drive(world, 5.0, 0.0, 2.0)
    assert world.truth.v == pytest.approx(fw.max_v, abs=1e-3)
    assert world.firmware.faults & FaultBits.COMMAND_LIMIT
    # a command whose wheels exceed max_wheel_speed is scaled down, radius v / w kept
    world = enabled_world()
    drive(world, 1.2, 2.0, 2.0)
    truth = world.truth
    assert max(abs(truth.v_left), abs(truth.v_right)) == pytest.approx(
        CONFIG.chassis.max_wheel_speed, abs=1e-3
    )
    assert truth.v / truth.w == pytest.approx(1.2 / 2.0, rel=1e-3)


def test_non_finite_and_stale_commands_are_counted_and_dropped() -> None:
    world = enabled_world()
    drive(world, 0.5, 0.0, 1.0)
    world.receive(DriveCommand(math.nan, 0.0), counter=3)
    world.receive(DriveCommand(0.0, math.inf), counter=4)
    world.receive(DriveCommand(0.0, 0.0), counter=5, fresh=False)
    world.step(0.1)
    assert world.truth.v == pytest.approx(0.5, abs=1e-3)
    assert world.firmware.counts["non_finite"] == 2 and world.firmware.counts["stale"] == 1


def test_version_on_start_and_on_request() -> None:
    world = World(CONFIG)
    world.step(STEP)
    versions = [m for m in world.outputs() if isinstance(m, Version)]
    assert versions == [version_message()]
    world.receive(Control(ControlAction.REQUEST_VERSION))
    world.step(STEP)
    assert [m for m in world.outputs() if isinstance(m, Version)] == [version_message()]
    other = World(dataclasses.replace(CONFIG, firmware=FirmwareConfig(fingerprint=0x1234)))
    other.step(STEP)
    assert [m.fingerprint for m in other.outputs() if isinstance(m, Version)] == [0x1234]


def test_telemetry_rates_and_status_contents() -> None:
    world = enabled_world()
    outputs = drive(world, 0.5, 0.2, 10.0)
    kinds = [type(m) for m in outputs]
    assert kinds.count(WheelOdometry) == 1000 and kinds.count(Imu) == 1000 and kinds.count(Status) == 100
    assert sum(isinstance(m, bytes) for m in outputs) == 100  # GNSS epochs at 10 Hz
    status = [m for m in outputs if isinstance(m, Status)][-1]
    assert status.mode == ChassisMode.ENABLED and status.battery_voltage == CONFIG.firmware.battery_voltage
    assert 1 <= status.last_command_counter <= 15


def test_odometry_is_quantised_and_imu_carries_its_bias() -> None:
    world = enabled_world()
    outputs = drive(world, 0.5, 0.2, 10.0)
    odometry = np.array([(m.v_left, m.v_right) for m in outputs if isinstance(m, WheelOdometry)][200:])
    truth_left, truth_right = world.truth.v_left, world.truth.v_right
    quantum = 1.0 / (CONFIG.encoders.counts_per_metre / CONFIG.firmware.odometry_rate)  # [m/s]
    assert np.abs(odometry - [truth_left, truth_right]).max() <= quantum + 1e-9
    assert odometry.mean(axis=0) == pytest.approx([truth_left, truth_right], abs=quantum / 10)
    steps = np.unique(np.round(odometry[:, 0] / quantum, 6))
    assert np.allclose(steps, np.round(steps))  # whole counts per period
    yaw = np.array([m.yaw_rate for m in outputs if isinstance(m, Imu)][200:])
    noise = CONFIG.imu.yaw_rate_noise
    assert yaw.mean() == pytest.approx(0.2 + CONFIG.imu.yaw_rate_bias, abs=5 * noise / math.sqrt(len(yaw)))
    assert yaw.std() == pytest.approx(noise, rel=0.1)


def test_same_seed_same_run_other_seed_other_noise() -> None:
    def run(seed: int) -> list:
        return drive(enabled_world(dataclasses.replace(CONFIG, seed=seed)), 0.5, 0.3, 2.0)

    assert run(7) == run(7)
    assert run(7) != run(8)


def test_reboot_goes_silent_then_reports_rebooted_idle_and_version() -> None:
    faults = FaultConfig(reboot_at=2.0)
    config = dataclasses.replace(CONFIG, faults=faults)
    world = enabled_world(config)
    before = drive(world, 0.5, 0.0, 2.0)
    assert any(isinstance(m, WheelOdometry) for m in before)
    during = [
        m for m in drive(world, 0.5, 0.0, config.firmware.reboot_duration - 0.01) if not isinstance(m, bytes)
    ]
    assert during == [] and speed(world) == 0.0  # silent, wheels braked
    after = [m for m in idle(world, 0.2) if not isinstance(m, bytes)]
    assert isinstance(after[0], Version)
    status = next(m for m in after if isinstance(m, Status))
    assert status.mode == ChassisMode.IDLE and status.faults == FaultBits.REBOOTED
    assert status.last_command_counter == 0


def test_fault_times_from_the_host_shift_every_timed_fault_and_keep_the_others() -> None:
    """``times_from = "host"``: the server arms ``shifted(t0)`` at the host's first frame, with
    ``untimed()`` until then (the wire faults that are not timed apply throughout)."""
    faults = FaultConfig(
        drop_probability=0.1,
        disconnect=(8.0, 10.0),
        gnss_outage=(7.0, 17.0),
        rtk_float=(1.0, 2.0),
        reboot_at=8.0,
        times_from="host",
    )
    shifted = faults.shifted(1.5)
    assert (shifted.disconnect, shifted.gnss_outage, shifted.rtk_float) == (
        (9.5, 11.5),
        (8.5, 18.5),
        (2.5, 3.5),
    )
    assert shifted.reboot_at == 9.5 and shifted.drop_probability == 0.1
    untimed = faults.untimed()
    assert (untimed.disconnect, untimed.gnss_outage, untimed.rtk_float, untimed.reboot_at) == (None,) * 4
    assert untimed.drop_probability == 0.1


def test_a_reboot_armed_at_the_hosts_first_frame_happens_once_then() -> None:
    config = dataclasses.replace(CONFIG, faults=FaultConfig(reboot_at=0.5, times_from="host"))
    world = World(dataclasses.replace(config, faults=config.faults.untimed()))
    idle(world, 1.0)  # no host yet: no reboot at 0.5 s
    assert world.firmware.counts["reboots"] == 0
    world.set_faults(config.faults.shifted(world.t))  # the host's first frame at 1.0 s
    idle(world, 0.4)
    assert world.firmware.counts["reboots"] == 0
    idle(world, 0.2)
    assert world.firmware.counts["reboots"] == 1
    world.set_faults(config.faults.shifted(world.t))  # armed again: a reboot done is not done again
    idle(world, 1.0)
    assert world.firmware.counts["reboots"] == 1

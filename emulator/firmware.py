"""The STM32 chassis firmware as a state machine on a clock it is given (no clock inside).

Modes (``ChassisMode``): IDLE -> ENABLED by ``ENABLE``; ENABLED -> IDLE by ``DISABLE``; any -> ESTOP by
``ESTOP`` (wheels braked at once); ESTOP or FAULT -> IDLE by ``CLEAR_FAULTS``. While enabled, a drive
command must arrive every ``watchdog_timeout``: otherwise the wheel setpoints ramp to zero at
``stop_decel``, the WATCHDOG bit latches and the mode becomes FAULT. Commands are limited again on the
chassis (``max_v``, ``max_w``, the wheel speed limit, keeping the turning radius); a clamp latches
COMMAND_LIMIT. A restart (``reboot``) leaves the firmware silent for ``reboot_duration``, then IDLE
with REBOOTED set and the Version message sent, as on power-up. On an authenticated link a host frame
that fails verification never reaches the firmware; it latches AUTH (``auth_failed``).

Each Status carries ``command_age`` (SPEC.md 8.4): the firmware stamps the time it took in the drive
command it echoes (the ``t`` it was handed it at) and, when it builds a Status, sends the time since
then on the clock of its last ``update``, as an STM32 would from its ms tick.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass

from emulator.config import FirmwareConfig
from emulator.physics import wheel_speeds
from protocols.messages import (
    COMMAND_AGE_UNKNOWN,
    ChassisMode,
    Control,
    ControlAction,
    DriveCommand,
    FaultBits,
    Heartbeat,
    Message,
    Status,
    Version,
)


class Schedule:
    """A periodic event at ``rate`` [Hz] on a given clock: ``due(t)`` lists the event times that
    were reached since the last call (none, one, or more after a long step). The times are exact
    multiples of the period from ``start``, so the schedule does not drift however it is stepped."""

    def __init__(self, rate: float, start: float = 0.0) -> None:
        self.period = 1.0 / rate  # [s]
        self._start = start
        self._next_index = 1

    def due(self, t: float) -> list[float]:
        """The event times [s] reached by ``t`` [s] since the previous call, oldest first."""
        ended = math.floor((t - self._start) / self.period + 1e-9)
        times = [self._start + k * self.period for k in range(self._next_index, ended + 1)]
        self._next_index = max(self._next_index, ended + 1)
        return times

    def restart(self, start: float) -> None:
        """Begin again from ``start`` [s] (after a reboot)."""
        self._start = start
        self._next_index = 1


@dataclass(frozen=True, slots=True)
class Limits:
    """What the chassis allows: command limits and the wheel speed limit."""

    max_v: float  # [m/s]
    max_w: float  # [rad/s]
    max_wheel_speed: float  # [m/s]
    track_width: float  # [m]


def limit_command(v: float, w: float, limits: Limits) -> tuple[float, float, bool]:
    """Wheel setpoints (left, right) [m/s] for a drive command, and whether it was clamped.

    v and w are clamped to their limits; if a wheel would then exceed its speed limit both wheels
    are scaled down together, which keeps the turning radius v / w (Eq. 2).
    """
    v_c = min(max(v, -limits.max_v), limits.max_v)
    w_c = min(max(w, -limits.max_w), limits.max_w)
    left, right = wheel_speeds(v_c, w_c, limits.track_width)
    peak = max(abs(left), abs(right))
    scaled = peak > limits.max_wheel_speed
    if scaled:
        k = limits.max_wheel_speed / peak
        left, right = left * k, right * k
    return left, right, scaled or v_c != v or w_c != w


def _ramp(value: float, target: float, step: float) -> float:
    """``value`` moved toward ``target`` by at most ``step``."""
    if value < target:
        return min(value + step, target)
    return max(value - step, target)


class Firmware:
    """The chassis state machine. Feed it host messages with :meth:`receive` and ask it for the wheel
    setpoints each physics step with :meth:`update`; both take the time [s] from the caller."""

    def __init__(self, config: FirmwareConfig, limits: Limits, version: Version, t: float = 0.0) -> None:
        self.config = config
        self.limits = limits
        self.version = version
        self.counts: Counter[str] = Counter()  # drive commands ignored / rejected, by reason
        self._booting_until: float | None = None  # [s] end of a restart in progress
        self._boot(t)

    def _boot(self, t: float) -> None:
        self.mode = ChassisMode.IDLE
        self.faults = FaultBits.NONE
        self.last_command_counter = 0
        self._taken_at: float | None = None  # [s] when the echoed drive command was taken in
        self._now = t  # [s] the clock of the last update (or of the boot)
        self.host_state = 0
        self.brake = False  # True: wheels stopped at once (e-stop, motor drivers off)
        self._target = (0.0, 0.0)  # [m/s] left, right: the last accepted command
        self._setpoint = (0.0, 0.0)  # [m/s] what the speed loops get
        self._last_drive_t = t
        self._outbox: list[Message] = [self.version]

    @property
    def running(self) -> bool:
        """False while the firmware restarts (no telemetry, no command handling)."""
        return self._booting_until is None

    def reboot(self, t: float) -> None:
        """The chassis restarts at ``t`` [s]: silent and braked for ``reboot_duration``, then IDLE."""
        self._boot(t)
        self._outbox.clear()
        self.brake = True
        self._booting_until = t + self.config.reboot_duration
        self.counts["reboots"] += 1

    def receive(self, message: Message, t: float, counter: int = 0, fresh: bool = True) -> None:
        """Act on one host message at ``t`` [s]. ``counter`` is its E2E rolling counter; a drive
        command that is not ``fresh`` (a repeated or out-of-sequence counter) is counted and dropped.
        Mode changes are acted on whatever their counter: each is idempotent, and a host that has
        just reconnected restarts its counters."""
        self._finish_boot(t)
        if not self.running:
            self.counts["while_booting"] += 1
            return
        if isinstance(message, DriveCommand) and not fresh:
            self.counts["stale"] += 1  # a repeated command must not feed the watchdog
            return
        if isinstance(message, DriveCommand):
            self._drive(message, t, counter)
        elif isinstance(message, Control):
            self._control(message.action, t)
        elif isinstance(message, Heartbeat):
            self.host_state = message.host_state
        else:
            self.counts["unexpected_message"] += 1

    def auth_failed(self, count: int = 1) -> None:
        """``count`` host frames failed authentication (unsigned, unknown key, bad signature,
        replayed; the link dropped them): latch AUTH so the host sees it in Status. The mode is
        left alone: a forger must not be able to stop the robot, only a genuine e-stop does, and
        without genuine drive commands the watchdog stops it anyway."""
        if count > 0:
            self.faults |= FaultBits.AUTH
            self.counts["auth_rejected"] += count

    def _drive(self, command: DriveCommand, t: float, counter: int) -> None:
        if not (math.isfinite(command.v) and math.isfinite(command.w)):
            self.counts["non_finite"] += 1
            return
        if self.mode != ChassisMode.ENABLED:
            self.counts["not_enabled"] += 1
            return
        left, right, clamped = limit_command(command.v, command.w, self.limits)
        if clamped:
            self.faults |= FaultBits.COMMAND_LIMIT
        self._target = (left, right)
        self._last_drive_t = t
        self.last_command_counter = counter
        self._taken_at = t
        self.counts["applied"] += 1

    def _control(self, action: ControlAction, t: float) -> None:
        if action == ControlAction.ENABLE:
            if self.mode == ChassisMode.IDLE:
                self.mode = ChassisMode.ENABLED
                self._target = (0.0, 0.0)
                self._last_drive_t = t
            elif self.mode != ChassisMode.ENABLED:
                self.counts["enable_refused"] += 1
        elif action == ControlAction.DISABLE:
            if self.mode == ChassisMode.ENABLED:
                self.mode = ChassisMode.IDLE
        elif action == ControlAction.ESTOP:
            self.mode = ChassisMode.ESTOP
            self.faults |= FaultBits.ESTOP
            self._stop_at_once()
        elif action == ControlAction.CLEAR_FAULTS:
            self.faults = FaultBits.NONE
            if self.mode in (ChassisMode.ESTOP, ChassisMode.FAULT):
                self.mode = ChassisMode.IDLE
            self.brake = False
        elif action == ControlAction.REQUEST_VERSION:
            self._outbox.append(self.version)

    def _stop_at_once(self) -> None:
        self.brake = True
        self._target = (0.0, 0.0)
        self._setpoint = (0.0, 0.0)

    def _finish_boot(self, t: float) -> None:
        if self._booting_until is not None and t >= self._booting_until:
            # the restart is over: power-up state, REBOOTED latched, Version announced
            self._booting_until = None
            self.faults = FaultBits.REBOOTED
            self.brake = False
            self._outbox.append(self.version)

    def update(self, t: float, dt: float) -> tuple[float, float]:
        """The wheel setpoints (left, right) [m/s] for the step ending at ``t`` [s], of length ``dt``.

        Runs the watchdog; outside ENABLED the setpoints ramp to zero at ``stop_decel``.
        """
        self._finish_boot(t)
        self._now = t
        if self.mode == ChassisMode.ENABLED and t - self._last_drive_t > self.config.watchdog_timeout:
            self.mode = ChassisMode.FAULT
            self.faults |= FaultBits.WATCHDOG
            self.counts["watchdog_trips"] += 1
        if self.brake:
            self._setpoint = (0.0, 0.0)
            return self._setpoint
        target = self._target if self.mode == ChassisMode.ENABLED else (0.0, 0.0)
        if self.mode == ChassisMode.ENABLED:
            self._setpoint = target
        else:
            ramp = self.config.stop_decel * dt
            self._setpoint = (_ramp(self._setpoint[0], 0.0, ramp), _ramp(self._setpoint[1], 0.0, ramp))
        return self._setpoint

    def command_age(self) -> float:
        """[s] since the echoed drive command was taken in, on the clock of the last :meth:`update`
        (the codec rounds it to 1 ms and saturates it at 255 ms, which also means not known), or
        ``COMMAND_AGE_UNKNOWN`` while none was applied since the boot."""
        if self._taken_at is None:
            return COMMAND_AGE_UNKNOWN
        return max(self._now - self._taken_at, 0.0)

    def status(self) -> Status:
        """The Status telemetry message now (the time of the last :meth:`update`)."""
        return Status(
            mode=self.mode,
            faults=self.faults,
            battery_voltage=self.config.battery_voltage,
            last_command_counter=self.last_command_counter,
            command_age=self.command_age(),
        )

    def take_outbox(self) -> list[Message]:
        """Messages the firmware sends on its own (Version on start and on request), oldest first."""
        out, self._outbox = self._outbox, []
        return out

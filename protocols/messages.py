"""The messages of the chassis protocol, as typed values.

These dataclasses are what the host and the emulator hand to the link and get back from it. Their
wire layout (CAN id, signals, scaling, E2E counter and CRC) is defined once in ``orchard.dbc``;
``protocols.codec`` maps between the two. SI units throughout.

Direction is in the name's docstring: host -> chassis or chassis -> host.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass


class ControlAction(enum.IntEnum):
    """What a :class:`Control` message asks of the chassis."""

    NONE = 0
    ENABLE = 1  # idle -> enabled: drive commands are applied
    DISABLE = 2  # enabled -> idle: ramp to zero, ignore drive commands
    ESTOP = 3  # any -> e-stop: wheels stopped immediately; leave only by CLEAR_FAULTS
    CLEAR_FAULTS = 4  # clear latched fault bits; e-stop/fault -> idle
    REQUEST_VERSION = 5  # ask the chassis to send its Version message now


class ChassisMode(enum.IntEnum):
    """The chassis firmware's state machine, reported in :class:`Status`."""

    IDLE = 0
    ENABLED = 1
    ESTOP = 2
    FAULT = 3


class FaultBits(enum.IntFlag):
    """Latched fault bits reported in :class:`Status`; cleared by ``ControlAction.CLEAR_FAULTS``."""

    NONE = 0
    WATCHDOG = 1 << 0  # no valid drive command within the watchdog time while enabled
    ESTOP = 1 << 1  # e-stop requested (by the host or a physical button)
    MOTOR = 1 << 2  # a motor driver reported a fault
    LOW_BATTERY = 1 << 3  # battery below its threshold
    COMMAND_LIMIT = 1 << 4  # a command exceeded the chassis limits and was clamped
    REBOOTED = 1 << 5  # the chassis restarted since the last CLEAR_FAULTS
    AUTH = 1 << 6  # a command failed authentication (signed links)


@dataclass(frozen=True, slots=True)
class DriveCommand:
    """host -> chassis: body velocity setpoint. v [m/s] forward, w [rad/s] counter-clockwise."""

    v: float
    w: float


@dataclass(frozen=True, slots=True)
class Control:
    """host -> chassis: a mode change or request."""

    action: ControlAction


@dataclass(frozen=True, slots=True)
class Heartbeat:
    """host -> chassis: the host is alive (sent while no drive commands flow, e.g. when idle).

    host_state [-]: the host supervisor's state number, for the firmware's diagnostics only.
    """

    host_state: int


@dataclass(frozen=True, slots=True)
class WheelOdometry:
    """chassis -> host: measured wheel surface speeds, v_left and v_right [m/s]."""

    v_left: float
    v_right: float


@dataclass(frozen=True, slots=True)
class Imu:
    """chassis -> host: yaw_rate [rad/s] about +z (up), accel_x (forward), accel_y (left) [m/s^2]."""

    yaw_rate: float
    accel_x: float
    accel_y: float


#: ``Status.command_age`` [s] of a chassis that cannot tell: no drive command applied since it
#: started, one taken in 255 ms or more before, or a protocol 1.1 chassis (no such field: SPEC.md 8.4)
COMMAND_AGE_UNKNOWN = 0.255


@dataclass(frozen=True, slots=True)
class Status:
    """chassis -> host: firmware mode, latched faults, battery voltage [V], the rolling counter of
    the last drive command the chassis applied (so the host sees its commands arrive), and
    ``command_age`` [s]: how long before this Status left the chassis had taken that command in
    (1 ms resolution; :data:`COMMAND_AGE_UNKNOWN` when it cannot tell, see :meth:`known_age`)."""

    mode: ChassisMode
    faults: FaultBits
    battery_voltage: float
    last_command_counter: int
    command_age: float = COMMAND_AGE_UNKNOWN

    def known_age(self) -> float | None:
        """``command_age`` [s], or None when the chassis does not know it (raw 255)."""
        return known_command_age(self.command_age)


def known_command_age(age: float) -> float | None:
    """A received ``Status.command_age`` [s], or None for the reserved raw 255 (and anything beyond
    254 ms, which a correct sender cannot have sent as a known age)."""
    return age if age < COMMAND_AGE_UNKNOWN - 0.0005 else None


@dataclass(frozen=True, slots=True)
class Version:
    """chassis -> host: protocol version and the fingerprint of the DBC the firmware was built from.

    A host refuses a chassis whose fingerprint differs from its own (see ``protocols.codec``).
    """

    major: int
    minor: int
    fingerprint: int


@dataclass(frozen=True, slots=True)
class CommandTimestamp:
    """host -> chassis, signed CAN links only: the signing timestamp [10 us since 2015-01-01 UTC] of
    the command frame just before it (SPEC.md 4.4): ``timestamp_lo | timestamp_hi << 16``. Sent and
    consumed by the link, not by users."""

    timestamp_lo: int
    timestamp_hi: int

    @property
    def timestamp(self) -> int:
        """The 48-bit signing timestamp [10 us]."""
        return self.timestamp_lo | self.timestamp_hi << 16


@dataclass(frozen=True, slots=True)
class CommandSignature:
    """host -> chassis, signed CAN links only: key id and the first 5 bytes of the tag of the
    command frame before its :class:`CommandTimestamp` (SPEC.md 4.4): byte 0 in ``tag_lo``, bytes
    1..4 little-endian in ``tag_hi``. Link-internal."""

    key_id: int
    tag_lo: int
    tag_hi: int

    @property
    def tag(self) -> bytes:
        """The 5-byte truncated tag, in wire order."""
        return bytes((self.tag_lo,)) + self.tag_hi.to_bytes(4, "little")


Message = (
    DriveCommand
    | Control
    | Heartbeat
    | WheelOdometry
    | Imu
    | Status
    | Version
    | CommandTimestamp
    | CommandSignature
)

#: link-internal companions of a signed CAN command (SPEC.md 4.4)
SIGNATURE_COMPANIONS = (CommandTimestamp, CommandSignature)
HOST_TO_CHASSIS = (DriveCommand, Control, Heartbeat) + SIGNATURE_COMPANIONS
CHASSIS_TO_HOST = (WheelOdometry, Imu, Status, Version)

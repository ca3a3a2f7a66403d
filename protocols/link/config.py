"""The ``[link]`` table of a config file: everything about a link a user can change, with units."""

from __future__ import annotations

from dataclasses import dataclass

from protocols.configfile import non_negative, positive, spec

#: CAN bit rates an slcan adapter accepts (python-can's ``S0``..``S8`` codes).
SLCAN_BITRATES: tuple[int, ...] = (
    10_000,
    20_000,
    50_000,
    83_300,
    100_000,
    125_000,
    250_000,
    500_000,
    750_000,
    1_000_000,
)


@dataclass(frozen=True)
class LinkConfig:
    """How to open and run a link. ``open_link`` arguments given explicitly override these."""

    port: str = spec(
        "",
        doc="port string: /dev/ttyUSB0, spy:///dev/ttyUSB0, socketcan:can0, "
        "slcan:/dev/ttyACM0@115200, socketcand:HOST:PORT/can0, virtual:bus0",
    )
    baudrate: int = spec(
        1_000_000,
        unit="Bd",
        check=lambda v: v > 0,
        rule="> 0",
        doc="serial baud rate (ignored by ptys and USB CDC devices)",
    )
    exclusive: bool = spec(True, doc="lock the serial port so a second process gets a clear error")
    write_timeout: float = positive(
        "s", 0.05, doc="longest a send may block on a full port before the frame is dropped and counted"
    )
    read_timeout: float = positive(
        "s", 0.05, doc="reader thread wake-up period (bounds close and reopen latency)"
    )
    reopen_interval: float = positive("s", 0.5, doc="time between attempts to reopen a vanished port")
    rx_queue: int = spec(
        8192,
        unit="frames",
        check=lambda v: v > 0,
        rule="> 0",
        doc="received frames kept until recv/poll; beyond, the oldest are dropped and counted",
    )
    can_bitrate: int = spec(
        500_000,
        unit="bit/s",
        check=lambda v: v in SLCAN_BITRATES,
        rule="one of " + ", ".join(map(str, SLCAN_BITRATES)),
        doc="CAN bit rate an slcan adapter is set to (socketcan: set with `ip link`)",
    )
    slcan_settle: float = non_negative(
        "s",
        0.0,
        doc="wait after opening an slcan tty before the first command "
        "(2 s for adapters that reset when opened)",
    )
    key_file: str = spec(
        "",
        doc="sign every host -> chassis frame with the 32-byte key in this file (64 hex digits, "
        "mode 600; SPEC.md 4.3); empty: unsigned",
    )
    key_id: int = spec(
        0,
        unit="-",
        check=lambda v: 0 <= v <= 255,
        rule="in [0, 255]",
        doc="the key id sent with each signature (which of the chassis' keys signed it)",
    )

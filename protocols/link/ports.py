"""Port strings: the one place that turns ``"/dev/ttyUSB0"`` or ``"slcan:/dev/ttyACM0@115200"`` into
a typed :class:`PortSpec`.

Grammar (``<scheme>:<rest>``, parsed once, no guessing)::

    /dev/ttyUSB0, /dev/pts/5, COM3          serial device path
    spy:///dev/ttyUSB0, loop://, socket://  any pyserial URL (``scheme://``), passed to serial_for_url
    socketcan:can0                          Linux SocketCAN interface (real robots)
    slcan:/dev/ttyACM0[@115200]             slcan USB adapter on a tty (optional tty baud rate)
    socketcand:127.0.0.1:29536/can0         remote bus through a socketcand daemon over TCP
    socketcand:[::1]:29536/can0             (IPv6 host in brackets)
    virtual:bus0                            python-can's in-process bus (one process only)

>>> parse_port("slcan:/dev/ttyACM0@115200")
PortSpec(interface='slcan', target='/dev/ttyACM0', tty_baudrate=115200, host='', tcp_port=0)
>>> parse_port("spy:///dev/ttyUSB0").interface
'serial'
>>> parse_port("socketcand:127.0.0.1:29536/can0")
PortSpec(interface='socketcand', target='can0', tty_baudrate=None, host='127.0.0.1', tcp_port=29536)
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Literal

from protocols.errors import PortStringError

Interface = Literal["serial", "socketcan", "slcan", "socketcand", "virtual"]

#: CAN interfaces named by a ``<name>:`` prefix (python-can interface names).
CAN_INTERFACES: tuple[str, ...] = ("socketcan", "slcan", "socketcand", "virtual")

_SCHEME = re.compile(r"^(?P<scheme>[A-Za-z][A-Za-z0-9+.\-]*):(?P<rest>.*)$", re.DOTALL)
_TCP = re.compile(
    r"^(?:\[(?P<v6>[0-9A-Fa-f:.]+)\]|(?P<host>[^:/\[\]]+)):(?P<port>\d{1,5})/(?P<channel>[^/\s]+)$"
)
_NAME = re.compile(r"^[A-Za-z0-9_.\-]+$")


@dataclass(frozen=True, slots=True)
class PortSpec:
    """A parsed port string.

    ``target`` is the serial device or URL (serial, slcan) or the CAN channel (socketcan,
    socketcand, virtual); ``tty_baudrate`` only for slcan (None: use the link's baud rate);
    ``host``/``tcp_port`` only for socketcand.
    """

    interface: Interface
    target: str
    tty_baudrate: int | None = None
    host: str = ""
    tcp_port: int = 0

    @property
    def is_can(self) -> bool:
        """True for the python-can interfaces, False for a serial byte stream."""
        return self.interface != "serial"

    def __str__(self) -> str:
        if self.interface == "serial":
            return self.target
        if self.interface == "slcan":
            return f"slcan:{self.target}" + (f"@{self.tty_baudrate}" if self.tty_baudrate else "")
        if self.interface == "socketcand":
            host = f"[{self.host}]" if ":" in self.host else self.host
            return f"socketcand:{host}:{self.tcp_port}/{self.target}"
        return f"{self.interface}:{self.target}"


def parse_port(port: str) -> PortSpec:
    """Parse a port string (grammar in the module docstring); raise PortStringError with one line."""
    if not isinstance(port, str) or not port.strip():
        raise PortStringError("empty port string (expected e.g. /dev/ttyUSB0 or socketcan:can0)")
    port = port.strip()
    match = _SCHEME.match(port)
    if match is None or len(match["scheme"]) == 1:  # no scheme, or a Windows drive letter
        return PortSpec("serial", port)
    scheme, rest = match["scheme"].lower(), match["rest"]
    if rest.startswith("//"):
        return PortSpec("serial", port)  # a pyserial URL: spy://, loop://, socket://, rfc2217://
    if scheme not in CAN_INTERFACES:
        known = ", ".join(f"{name}:" for name in CAN_INTERFACES)
        raise PortStringError(
            f"{port!r}: unknown interface {scheme!r} (known: a device path, a pyserial URL, {known})"
        )
    if not rest:
        raise PortStringError(
            f"{port!r}: {scheme}: needs a {'device' if scheme == 'slcan' else 'channel'} after the colon"
        )
    if scheme == "slcan":
        return _parse_slcan(port, rest)
    if scheme == "socketcand":
        return _parse_socketcand(port, rest)
    if not _NAME.match(rest):
        raise PortStringError(f"{port!r}: {rest!r} is not a valid {scheme} channel name")
    return PortSpec(scheme, rest)  # type: ignore[arg-type]


def _parse_slcan(port: str, rest: str) -> PortSpec:
    device, at, baud = rest.rpartition("@")
    if not at:
        return PortSpec("slcan", rest)
    if not device:
        raise PortStringError(f"{port!r}: slcan: needs a device before '@'")
    if not baud.isdigit() or int(baud) <= 0:
        raise PortStringError(
            f"{port!r}: slcan: tty baud rate after '@' must be a positive whole number, got {baud!r}"
        )
    return PortSpec("slcan", device, tty_baudrate=int(baud))


def _parse_socketcand(port: str, rest: str) -> PortSpec:
    match = _TCP.match(rest)
    if match is None:
        raise PortStringError(
            f"{port!r}: socketcand: expected HOST:PORT/CHANNEL, e.g. socketcand:127.0.0.1:29536/can0"
        )
    tcp_port = int(match["port"])
    if not 0 < tcp_port < 65536:
        raise PortStringError(f"{port!r}: socketcand: TCP port must be in 1..65535, got {tcp_port}")
    return PortSpec("socketcand", match["channel"], host=match["v6"] or match["host"], tcp_port=tcp_port)

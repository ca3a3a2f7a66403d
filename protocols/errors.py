"""The one root error of the ``protocols`` package and its few subclasses.

In the style of python-can's ``can/exceptions.py``: callers catch :class:`ProtocolError`; the CLI
shows its message as one line.
"""

from __future__ import annotations

from protocols.configfile import ConfigError


class ProtocolError(Exception):
    """Root of every user-facing error raised by ``protocols``."""


class LinkError(ProtocolError):
    """A link could not be opened or failed while open.

    Examples: the port does not exist (USB unplugged), no permission to open it, the port is already
    in use by another process, an unknown CAN interface name in the port string.
    """


class PortStringError(LinkError):
    """A port string does not parse (e.g. ``slcan:`` with no device, an unknown scheme)."""


class FrameError(ProtocolError):
    """One frame failed to decode. ``reason`` is a short stable key used by the rejection counters
    (``"crc"``, ``"cobs"``, ``"length"``, ``"unknown_id"``, ``"e2e_crc"``, ``"range"``...)."""

    def __init__(self, reason: str, detail: str = "") -> None:
        super().__init__(f"{reason}: {detail}" if detail else reason)
        self.reason = reason


class FingerprintMismatch(ProtocolError):
    """The peer was built from a different protocol spec (version or DBC fingerprint differ)."""


__all__ = [
    "ConfigError",
    "FingerprintMismatch",
    "FrameError",
    "LinkError",
    "PortStringError",
    "ProtocolError",
]

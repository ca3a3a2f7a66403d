"""The device side of an slcan (Lawicel ASCII) USB-CAN adapter, as a pure state machine.

A host opens an slcan adapter with python-can's real ``slcan`` interface; on this machine (no
SocketCAN) the emulator plays the adapter on a pty, so the host-side code path is the one used on
a robot with a CANable or Lawicel CANUSB. Commands answered (each ends with CR, ``\\r``)::

    Sn / sxxyy   set bit rate (only while closed)      -> CR, or BEL if open / bad code
    O / L        open (normal / listen-only)            -> CR (also when already open)
    C            close                                  -> CR
    V / v        hardware+software / firmware version   -> "Vhhss" / "vmmnn"
    N            serial number                          -> "Nxxxx"
    Zn           timestamps off (0) / on (1)            -> CR
    F            status flags                           -> "F00"
    tiiildd..    standard frame (id 3 hex, dlc, data)   -> "z" CR, frame passed to the bus
    Tiiiiiiiildd extended frame                         -> "Z" CR, counted as "extended_id"
    r / R        remote frames                          -> "z"/"Z" CR, counted as "remote_frame"

Anything else gets BEL (``\\a``) and is counted by reason; the parser never raises. Frames the
device puts on the host's line are ``tiiildd..[tttt]`` CR, with ``tttt`` the millisecond timestamp
(modulo 60000) when timestamps are on.
"""

from __future__ import annotations

import collections
import string
from collections.abc import Callable
from dataclasses import dataclass

OK = b"\r"
ERROR = b"\a"
_HEX = frozenset(string.hexdigits.encode())
_BITRATE_CODES = {
    ord(c): rate
    for c, rate in zip(
        "012345678", (10_000, 20_000, 50_000, 100_000, 125_000, 250_000, 500_000, 750_000, 1_000_000)
    )
}
_BITRATE_CODES[ord("9")] = 83_300  # python-can's S9


@dataclass(frozen=True, slots=True)
class SlcanIdentity:
    """What the adapter reports: ``V`` (hardware, software version, two decimal digits each),
    ``v`` (firmware version) and ``N`` (four-character serial number)."""

    hardware_version: int = 1
    software_version: int = 1
    serial_number: str = "ORCH"


class SlcanDevice:
    """Parse the host's slcan commands; format the frames the device sends back.

    ``feed(chunk)`` returns the standard CAN frames the host transmitted and the reply bytes to
    write back. ``rejected`` counts refused input by reason.
    """

    MAX_LINE = 64  # [bytes] longest command kept; longer lines are discarded up to the next CR

    def __init__(self, identity: SlcanIdentity = SlcanIdentity()) -> None:
        self.identity = identity
        self.is_open = False
        self.listen_only = False
        self.bitrate: int | None = None
        self.timestamps = False
        self.rejected: collections.Counter[str] = collections.Counter()
        self._line = bytearray()
        self._overlong = False

    def reset(self) -> None:
        """Back to power-on state (closed), e.g. when the host closed the port."""
        self.is_open = False
        self.listen_only = False
        self._line.clear()
        self._overlong = False

    def feed(self, chunk: bytes) -> tuple[list[tuple[int, bytes]], bytes]:
        frames: list[tuple[int, bytes]] = []
        reply = bytearray()
        for byte in chunk:
            if byte == 0x0D:  # CR ends a command
                if self._overlong:
                    self.rejected["slcan_overlong"] += 1
                    reply += ERROR
                else:
                    reply += self._command(bytes(self._line), frames)
                self._line.clear()
                self._overlong = False
            elif byte == 0x0A:  # LF after CR from some host tools: ignored
                continue
            elif len(self._line) >= self.MAX_LINE:
                self._overlong = True
            else:
                self._line.append(byte)
        return frames, bytes(reply)

    def format_frame(self, can_id: int, data: bytes, t: float = 0.0) -> bytes:
        """The line the device sends for a received standard frame; ``t`` [s] for the timestamp."""
        line = b"t%03X%d%s" % (can_id & 0x7FF, len(data), data.hex().upper().encode())
        if self.timestamps:
            line += b"%04X" % (int(t * 1000.0) % 60_000)
        return line + OK

    # -- commands -------------------------------------------------------------------------------

    def _command(self, line: bytes, frames: list[tuple[int, bytes]]) -> bytes:
        if not line:
            return OK
        op, arg = line[0:1], line[1:]
        if op == b"t":
            return self._frame(arg, 3, frames, b"z")
        if op == b"T":
            return self._frame(arg, 8, frames, b"Z")
        if op in (b"r", b"R"):
            return self._remote(arg, 3 if op == b"r" else 8, b"z" if op == b"r" else b"Z")
        if op == b"S" and len(arg) == 1 and arg[0] in _BITRATE_CODES:
            return self._while_closed(lambda: setattr(self, "bitrate", _BITRATE_CODES[arg[0]]))
        if op == b"s" and len(arg) == 4 and _is_hex(arg):
            return self._while_closed(lambda: setattr(self, "bitrate", None))
        if op in (b"O", b"L") and not arg:  # idempotent: python-can sends O twice when it sets a bit rate
            self.is_open, self.listen_only = True, op == b"L"
            return OK
        if op == b"C" and not arg:
            self.is_open = False
            return OK
        if op == b"V" and not arg:
            i = self.identity
            return b"V%02d%02d" % (i.hardware_version % 100, i.software_version % 100) + OK
        if op == b"v" and not arg:
            return b"v%02d%02d" % (self.identity.software_version % 100, 0) + OK
        if op == b"N" and not arg:
            return b"N" + self.identity.serial_number.encode()[:4].ljust(4, b"0") + OK
        if op == b"Z" and arg in (b"0", b"1"):
            self.timestamps = arg == b"1"
            return OK
        if op == b"F" and not arg:
            return b"F00" + OK
        if op in (b"d", b"D", b"b", b"B"):
            self.rejected["fd_frame"] += 1
            return ERROR
        self.rejected["slcan_syntax"] += 1
        return ERROR

    def _while_closed(self, apply: Callable[[], object]) -> bytes:
        if self.is_open:
            self.rejected["slcan_state"] += 1
            return ERROR
        apply()
        return OK

    def _frame(self, arg: bytes, id_len: int, frames: list[tuple[int, bytes]], ack: bytes) -> bytes:
        if len(arg) < id_len + 1 or not _is_hex(arg[:id_len]) or not 0x30 <= arg[id_len] <= 0x38:
            self.rejected["slcan_syntax"] += 1
            return ERROR
        dlc = arg[id_len] - 0x30
        payload = arg[id_len + 1 :]
        if len(payload) != 2 * dlc or (payload and not _is_hex(payload)):
            self.rejected["slcan_syntax"] += 1
            return ERROR
        if not self.is_open or self.listen_only:
            self.rejected["slcan_closed"] += 1
            return ERROR
        can_id = int(arg[:id_len], 16)
        if id_len == 8:
            self.rejected["extended_id"] += 1
        elif can_id > 0x7FF:
            self.rejected["slcan_syntax"] += 1
            return ERROR
        else:
            frames.append((can_id, bytes.fromhex(payload.decode("ascii"))))
        return ack + OK

    def _remote(self, arg: bytes, id_len: int, ack: bytes) -> bytes:
        if len(arg) != id_len + 1 or not _is_hex(arg[:id_len]) or not 0x30 <= arg[id_len] <= 0x38:
            self.rejected["slcan_syntax"] += 1
            return ERROR
        self.rejected["remote_frame"] += 1
        return ack + OK


def _is_hex(b: bytes) -> bool:
    return bool(b) and all(c in _HEX for c in b)

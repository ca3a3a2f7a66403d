"""Authenticated host -> chassis frames (SPEC.md section 4.3), in the spirit of MAVLink 2 signing.

A frame is signed with a shared 32-byte key. Its signature block is 15 bytes::

    offset  size  field
    0       1     key_id     which key signed it (so keys can be rotated)
    1       6     timestamp  u48 little-endian, 10 us units since 2015-01-01T00:00:00Z (MAVLink's epoch),
                             strictly increasing per key and sender
    7       8     tag        the first 8 bytes of HMAC-SHA256(key, MAC input)

The MAC input is the signed serial frame's bytes up to its tag (SPEC.md 4.3)::

    flags (0x01, SIGNED) | can_id u16 LE | data (0..8 bytes) | key_id u8 | timestamp u48 LE

so the tag covers the id (a payload replayed under another id fails), the data, the key id and the
timestamp. On CAN the same MAC input is used and the tag is cut to :data:`CAN_TAG_LENGTH` bytes to
fit the companion frames (SPEC.md 4.4).

A receiver holding the key classifies every frame (:class:`Verifier`) as one of
:class:`AuthVerdict`: ``ok``; ``unsigned`` (no signature block); ``unknown_key`` (a key id it does not
hold); ``bad_signature`` (wrong tag or tag length); ``replayed`` (an authentic frame whose timestamp is
not newer than the last accepted one of its key, or older than ``window`` behind the receiver's own
timestamp -- MAVLink's rule for a new stream). Only ``ok`` frames may be acted on.

Everything here is pure: no clock is read; a sender's time source is passed in as a function
returning timestamps (:func:`timestamp_from_unix` turns wall-clock seconds into one), and a receiver
may pass its own notion of the time to :meth:`Verifier.verify`.

>>> key = SigningKey.from_passphrase("orchard test key, never on a robot")
>>> block = sign(key, 1, 123456789, 0x020, bytes.fromhex("6b03f40106ff"))
>>> block.hex(" ")
'01 15 cd 5b 07 00 00 b4 a3 63 e3 b2 2a 61 b7'
>>> v = Verifier({1: key})
>>> v.verify(0x020, bytes.fromhex("6b03f40106ff"), parse_block(block)).value
'ok'
>>> v.verify(0x020, bytes.fromhex("6b03f40106ff"), parse_block(block)).value
'replayed'
"""

from __future__ import annotations

import collections
import enum
import hashlib
import hmac
import os
import stat
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

from protocols.errors import LinkError

FLAG_SIGNED = 0x01  # the serial frame's flags byte of a signed frame (SPEC.md 4.1)
KEY_LENGTH = 32  # [bytes] a shared key
KEY_ID_MAX = 0xFF
TIMESTAMP_BYTES = 6
TIMESTAMP_MAX = (1 << 48) - 1  # [10 us]
TIMESTAMP_UNITS_PER_SECOND = 100_000  # 10 us units
MAVLINK_EPOCH_UNIX = 1_420_070_400  # [s] 2015-01-01T00:00:00Z as a Unix time
TAG_LENGTH = 8  # [bytes] tag in a serial frame's signature block
CAN_TAG_LENGTH = 5  # [bytes] tag in a CAN CommandSignature frame (SPEC.md 4.4)
SIGNATURE_LENGTH = 1 + TIMESTAMP_BYTES + TAG_LENGTH  # 15 bytes
DEFAULT_WINDOW = 60 * TIMESTAMP_UNITS_PER_SECOND  # [10 us] one minute, as MAVLink
#: group and world permission bits a key file must not have (ssh's rule for private keys)
KEY_FILE_FORBIDDEN_MODE = 0o077


class AuthVerdict(enum.Enum):
    """What a keyed receiver makes of one frame; the value is the rejection counter's key."""

    OK = "ok"
    UNSIGNED = "unsigned"
    UNKNOWN_KEY = "unknown_key"
    BAD_SIGNATURE = "bad_signature"
    REPLAYED = "replayed"


#: the rejection reasons of a keyed receiver, in the order its checks run
AUTH_REJECT_REASONS = tuple(v.value for v in AuthVerdict if v is not AuthVerdict.OK)


@dataclass(frozen=True)
class SigningKey:
    """A shared 32-byte key. ``source`` names where it came from (never the key itself)."""

    secret: bytes = field(repr=False)
    source: str = "<memory>"

    def __post_init__(self) -> None:
        if len(self.secret) != KEY_LENGTH:
            raise LinkError(f"{self.source}: a signing key is {KEY_LENGTH} bytes, got {len(self.secret)}")

    @classmethod
    def from_passphrase(cls, passphrase: str) -> SigningKey:
        """SHA-256 of a passphrase as the key (as QGroundControl derives MAVLink keys); for tests and
        the published test vectors only -- a robot's key comes from :meth:`from_file`."""
        return cls(hashlib.sha256(passphrase.encode()).digest(), f"passphrase {passphrase!r}")

    @classmethod
    def from_file(cls, path: str | Path) -> SigningKey:
        """The key in ``path``: 64 hex digits (32 bytes), surrounding whitespace ignored.

        Refused with a one-line :class:`LinkError`, like ssh refuses a private key: a missing file,
        not a regular file, group or world permissions (mode & 0o077), or contents that are not 64 hex
        digits. Create one with ``python3 -c "import secrets; print(secrets.token_hex(32))" > FILE``
        and ``chmod 600 FILE``.
        """
        path = Path(path)
        try:
            fd = os.open(path, os.O_RDONLY | os.O_NOCTTY | os.O_NONBLOCK | os.O_CLOEXEC)
        except OSError as err:
            raise LinkError(f"key file {path}: {err.strerror or err}") from err
        try:
            st = os.fstat(fd)  # the file opened, not a name that may be swapped meanwhile
            if not stat.S_ISREG(st.st_mode):
                raise LinkError(f"key file {path}: not a regular file")
            mode = stat.S_IMODE(st.st_mode)
            if mode & KEY_FILE_FORBIDDEN_MODE:
                raise LinkError(
                    f"key file {path}: permissions 0{mode:03o} are too open (group or world "
                    f"can access it); run chmod 600 {path}"
                )
            raw = os.read(fd, 4 * KEY_LENGTH + 64)
        finally:
            os.close(fd)
        return cls(_parse_key_text(raw, path), str(path))


def _parse_key_text(raw: bytes, path: Path) -> bytes:
    text = raw.strip()
    try:
        secret = bytes.fromhex(text.decode("ascii"))
    except (UnicodeDecodeError, ValueError):
        secret = b""
    if len(secret) != KEY_LENGTH or len(text) != 2 * KEY_LENGTH:
        raise LinkError(f"key file {path}: expected {KEY_LENGTH} bytes as {2 * KEY_LENGTH} hex digits")
    return secret


@dataclass(frozen=True, slots=True)
class Signature:
    """The parts of a signature block: key id, timestamp [10 us] and (truncated) tag."""

    key_id: int
    timestamp: int
    tag: bytes


def timestamp_from_unix(t_unix: float) -> int:
    """A wall-clock time [s since 1970] as a signing timestamp [10 us since 2015-01-01 UTC], 0 before."""
    return max(0, int((t_unix - MAVLINK_EPOCH_UNIX) * TIMESTAMP_UNITS_PER_SECOND))


def next_timestamp(last: int, now: int) -> int:
    """The timestamp of the next frame: ``now`` [10 us], or ``last + 1`` if the clock has not moved on
    (MAVLink: +1 per frame, never backwards). Raises LinkError when the 48 bits are used up."""
    ts = now if now > last else last + 1
    if ts > TIMESTAMP_MAX:
        raise LinkError("signing timestamp exhausted its 48 bits: check the sender's clock")
    return ts


def mac_input(key_id: int, timestamp: int, can_id: int, data: bytes) -> bytes:
    """The bytes the tag authenticates: ``0x01 | can_id u16 LE | data | key_id | timestamp u48 LE``."""
    return (
        bytes((FLAG_SIGNED, can_id & 0xFF, can_id >> 8))
        + bytes(data)
        + bytes((key_id,))
        + timestamp.to_bytes(TIMESTAMP_BYTES, "little")
    )


def _check_fields(key_id: int, timestamp: int, can_id: int, data: bytes) -> None:
    if not 0 <= key_id <= KEY_ID_MAX:
        raise ValueError(f"key id {key_id} is not in 0..{KEY_ID_MAX}")
    if not 0 <= timestamp <= TIMESTAMP_MAX:
        raise ValueError(f"timestamp {timestamp} is not a 48-bit value")
    if not 0 <= can_id <= 0x7FF:
        raise ValueError(f"CAN id 0x{can_id:X} is not an 11-bit id")
    if len(data) > 8:
        raise ValueError(f"CAN payload of {len(data)} bytes exceeds 8")


def full_tag(key: SigningKey, key_id: int, timestamp: int, can_id: int, data: bytes) -> bytes:
    """HMAC-SHA256 (RFC 2104) of :func:`mac_input` under ``key``: all 32 bytes (callers truncate)."""
    _check_fields(key_id, timestamp, can_id, data)
    return hmac.digest(key.secret, mac_input(key_id, timestamp, can_id, data), hashlib.sha256)


def sign(key: SigningKey, key_id: int, timestamp: int, can_id: int, data: bytes) -> bytes:
    """The 15-byte signature block of one frame: key_id, timestamp u48 LE, 8-byte tag."""
    tag = full_tag(key, key_id, timestamp, can_id, data)[:TAG_LENGTH]
    return bytes((key_id,)) + timestamp.to_bytes(TIMESTAMP_BYTES, "little") + tag


def parse_block(block: bytes) -> Signature:
    """The parts of a 15-byte signature block; ValueError if it is not 15 bytes."""
    if len(block) != SIGNATURE_LENGTH:
        raise ValueError(f"a signature block is {SIGNATURE_LENGTH} bytes, got {len(block)}")
    return Signature(block[0], int.from_bytes(block[1:7], "little"), bytes(block[7:]))


class Signer:
    """The sending side: signs each frame with the next timestamp of ``clock``.

    ``clock()`` returns the sender's time in timestamp units [10 us] (e.g.
    ``lambda: timestamp_from_unix(time.time())``, or a counter persisted across restarts);
    timestamps never repeat or go backwards even when the clock does. ``last`` is the last timestamp
    this sender used (0: none). Not thread-safe: the link calls it under its send lock.
    """

    def __init__(self, key: SigningKey, key_id: int, clock: Callable[[], int], last: int = 0) -> None:
        if not 0 <= key_id <= KEY_ID_MAX:
            raise LinkError(f"key id {key_id} is not in 0..{KEY_ID_MAX}")
        self.key = key
        self.key_id = key_id
        self._clock = clock
        self.last = last

    def sign(self, can_id: int, data: bytes) -> bytes:
        """The signature block of one frame about to be sent (15 bytes)."""
        self.last = next_timestamp(self.last, self._clock())
        return sign(self.key, self.key_id, self.last, can_id, data)


class Verifier:
    """The receiving side: classifies frames (:class:`AuthVerdict`) and keeps the replay state.

    ``keys``: key id -> key. ``window`` [10 us]: a frame more than this behind the receiver's own
    timestamp is ``replayed`` even if its key has accepted nothing yet (MAVLink: one minute).
    The receiver's timestamp is the largest of every accepted timestamp and any ``now`` passed to
    :meth:`verify`. ``tag_length``: the tag length of this link's frames (8 serial, 5 CAN); any other
    length is ``bad_signature`` (no truncation below it is accepted). ``last``: accepted timestamps
    persisted from before a restart (key id -> timestamp), as :attr:`last` returns them.

    ``counts`` counts every verdict by its value; ``rejected`` is the number of frames not ``ok``.
    """

    def __init__(
        self,
        keys: Mapping[int, SigningKey],
        *,
        window: int = DEFAULT_WINDOW,
        tag_length: int = TAG_LENGTH,
        last: Mapping[int, int] | None = None,
    ) -> None:
        if not keys:
            raise LinkError("a verifier needs at least one key")
        for key_id in keys:
            if not 0 <= key_id <= KEY_ID_MAX:
                raise LinkError(f"key id {key_id} is not in 0..{KEY_ID_MAX}")
        if not 1 <= tag_length <= hashlib.sha256().digest_size:
            raise ValueError(f"tag length {tag_length} is not in 1..32")
        if window < 0:
            raise ValueError(f"window {window} is negative")
        self._keys = dict(keys)
        self.window = window
        self.tag_length = tag_length
        self.last: dict[int, int] = dict(last or {})
        self.local = max(self.last.values(), default=0)  # [10 us] the receiver's own timestamp
        self.counts: collections.Counter[str] = collections.Counter()
        self.rejected = 0

    def verify(
        self, can_id: int, data: bytes, signature: Signature | None, now: int | None = None
    ) -> AuthVerdict:
        """The verdict on one frame; accepting it advances its key's replay state. Never raises."""
        verdict = self._classify(can_id, data, signature, now)
        self.counts[verdict.value] += 1
        if verdict is not AuthVerdict.OK:
            self.rejected += 1
        return verdict

    def _classify(
        self, can_id: int, data: bytes, signature: Signature | None, now: int | None
    ) -> AuthVerdict:
        if now is not None and now > self.local:
            self.local = now
        if signature is None:
            return AuthVerdict.UNSIGNED
        key = self._keys.get(signature.key_id)
        if key is None:
            return AuthVerdict.UNKNOWN_KEY
        if len(signature.tag) != self.tag_length:
            return AuthVerdict.BAD_SIGNATURE
        try:
            expected = full_tag(key, signature.key_id, signature.timestamp, can_id, data)[: self.tag_length]
        except ValueError:  # a field out of range cannot come from a correct sender
            return AuthVerdict.BAD_SIGNATURE
        if not hmac.compare_digest(expected, signature.tag):
            return AuthVerdict.BAD_SIGNATURE
        ts = signature.timestamp
        if ts <= self.last.get(signature.key_id, -1) or ts + self.window < self.local:
            return AuthVerdict.REPLAYED
        self.last[signature.key_id] = ts
        self.local = max(self.local, ts)
        return AuthVerdict.OK


__all__ = [
    "AUTH_REJECT_REASONS",
    "CAN_TAG_LENGTH",
    "DEFAULT_WINDOW",
    "KEY_LENGTH",
    "MAVLINK_EPOCH_UNIX",
    "SIGNATURE_LENGTH",
    "TAG_LENGTH",
    "TIMESTAMP_MAX",
    "AuthVerdict",
    "Signature",
    "Signer",
    "SigningKey",
    "Verifier",
    "full_tag",
    "mac_input",
    "next_timestamp",
    "parse_block",
    "sign",
    "timestamp_from_unix",
]

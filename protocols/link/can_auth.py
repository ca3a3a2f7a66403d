"""Signed commands on CAN (SPEC.md 4.4): a command frame followed by ``CommandTimestamp`` and
``CommandSignature``, which carry the timestamp and a 5-byte tag of the serial signature scheme.

``companions(block)`` gives the two messages a signing sender writes after a command;
:class:`CanAuthenticator` is the keyed receiver's side: it holds the last command frame until its
companions complete it, verifies it with a :class:`~protocols.signing.Verifier` and releases it
only when the verdict is ``ok``. Pure: no I/O, no clock.
"""

from __future__ import annotations

from protocols import codec
from protocols.errors import FrameError
from protocols.messages import CommandSignature, CommandTimestamp
from protocols.signing import CAN_TAG_LENGTH, AuthVerdict, Signature, Verifier, parse_block


def companions(block: bytes) -> tuple[CommandTimestamp, CommandSignature]:
    """The two frames that follow a command signed with the 15-byte ``block`` (SPEC.md 4.4)."""
    sig = parse_block(block)
    tag = sig.tag[:CAN_TAG_LENGTH]
    return (
        CommandTimestamp(sig.timestamp & 0xFFFF, sig.timestamp >> 16),
        CommandSignature(sig.key_id, tag[0], int.from_bytes(tag[1:], "little")),
    )


class CanAuthenticator:
    """Pairs each command frame with the companions that follow it and verifies it.

    ``feed(can_id, data)`` returns the frames to deliver (a verified command) and the rejection
    reasons to count: a verdict (``unsigned``, ``unknown_key``, ``bad_signature``, ``replayed``), an
    E2E reason of a damaged companion, or ``orphan_signature`` for companions with no command
    before them. A command is judged ``unsigned`` when the next command arrives instead of its
    companions (so the last unsigned command of a burst is counted when the next frame comes).
    """

    def __init__(self, verifier: Verifier) -> None:
        self._verifier = verifier
        # the companions' CAN ids, looked up here (the codec is built on first use, not at import)
        self._timestamp_id = codec.can_id_of(CommandTimestamp)
        self._signature_id = codec.can_id_of(CommandSignature)
        self._pending: tuple[int, bytes] | None = None
        self._timestamp: int | None = None

    def feed(self, can_id: int, data: bytes) -> tuple[list[tuple[int, bytes]], list[str]]:
        if can_id != self._timestamp_id and can_id != self._signature_id:
            reasons = []
            if self._pending is not None:  # its companions never came
                reasons.append(self._verifier.verify(*self._pending, None).value)
            self._pending, self._timestamp = (can_id, bytes(data)), None
            return [], reasons
        try:
            message, _ = codec.decode(can_id, data)
        except FrameError as err:
            return [], [err.reason]
        if isinstance(message, CommandTimestamp):
            if self._pending is None:
                return [], ["orphan_signature"]
            self._timestamp = message.timestamp
            return [], []
        assert isinstance(message, CommandSignature)  # the only other companion
        pending, timestamp = self._pending, self._timestamp
        self._pending = self._timestamp = None
        if pending is None or timestamp is None:
            return [], ["orphan_signature"]
        verdict = self._verifier.verify(*pending, Signature(message.key_id, timestamp, message.tag))
        if verdict is AuthVerdict.OK:
            return [pending], []
        return [], [verdict.value]


__all__ = ["CanAuthenticator", "companions"]

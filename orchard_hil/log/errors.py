"""Errors of the session log: one root, :class:`LogError`, shown by the CLI as one line."""

from __future__ import annotations

from orchard_hil.errors import OrchardHilError


class LogError(OrchardHilError):
    """A session log cannot be written or read.

    Examples: the log directory is not writable, the disk is full, the file given to ``replay`` is
    not an MCAP file, a write after the log was closed.
    """


class UnknownTopic(LogError, KeyError):
    """A topic that is not in :data:`orchard_hil.log.topics.TOPICS` (a typo in a writer)."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0]) if self.args else ""


class NotMcap(LogError):
    """The file is not an MCAP file (wrong magic), or is empty."""

"""The one root error of the ``emulator`` package (shown by its CLI as one line, exit code 2)."""

from __future__ import annotations


class EmulatorError(Exception):
    """A user-facing emulator error: a bad scenario, a port that cannot be created, a bad fault spec."""

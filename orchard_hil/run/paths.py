"""Directories for session logs: made when a session really starts, removed again when it did not.

A run refused before it starts (bad port, no chassis, emulator that refuses its table) must leave
nothing behind, not even an empty ``logs/``.
"""

from __future__ import annotations

from pathlib import Path

from orchard_hil.errors import OrchardHilError


def make_dirs(path: Path) -> list[Path]:
    """``mkdir -p path``; returns the directories it created, deepest first.

    Raises OrchardHilError (one line) when a directory cannot be created.
    """
    try:
        missing = [p for p in (path, *path.parents) if not p.exists()]  # stat itself may be refused
        path.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise OrchardHilError(f"{path}: cannot create the log directory ({err.strerror or err})") from err
    return missing


def remove_empty_dirs(created: list[Path]) -> None:
    """Remove the directories :func:`make_dirs` created, deepest first, while they are empty."""
    for d in created:
        try:
            d.rmdir()
        except OSError:  # not empty (something was written) or already gone: keep the rest
            return

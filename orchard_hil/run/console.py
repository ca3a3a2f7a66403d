"""The run's console: one status line updated in place, event lines, and the end-of-session summary.

On a terminal the status line is redrawn with a carriage return; when the output is not a terminal
(CI, a pipe) only event lines and the summary are printed, so logs stay readable.
"""

from __future__ import annotations

import math
import sys
from typing import Any, TextIO


class Console:
    def __init__(self, stream: TextIO | None = None, *, quiet: bool = False) -> None:
        self.stream = stream or sys.stderr
        self.quiet = quiet
        self.live = not quiet and hasattr(self.stream, "isatty") and self.stream.isatty()
        self._width = 0

    def _clear(self) -> None:
        if self.live and self._width:
            self.stream.write("\r" + " " * self._width + "\r")
            self._width = 0

    def status(self, line: str) -> None:
        """Redraw the status line (terminals only)."""
        if not self.live:
            return
        self._clear()
        self.stream.write(line)
        self.stream.flush()
        self._width = len(line)

    def event(self, line: str) -> None:
        """Print one event line (a state change, a warning) above the status line."""
        if self.quiet:
            return
        self._clear()
        self.stream.write(line + "\n")
        self.stream.flush()

    def summary(self, rows: list[tuple[str, Any]]) -> None:
        """Print the end-of-session summary as aligned ``key: value`` rows (always, even when quiet)."""
        self._clear()
        width = max((len(k) for k, _ in rows), default=0)
        for key, value in rows:
            self.stream.write(f"{key:<{width}}  {fmt(value)}\n")
        self.stream.flush()


def fmt(value: Any) -> str:
    if isinstance(value, float):
        if math.isnan(value):
            return "n/a"
        return f"{value:.4g}"
    return str(value)


def status_line(
    *,
    t: float,
    state: str,
    rate_hz: float,
    cross_track: float,
    heading_error: float,
    v: float,
    w: float,
    frames_in: int,
    rejected: int,
    skipped: int,
) -> str:
    return (
        f"t={t:7.1f}s  {state:<9} {rate_hz:6.1f} Hz  xte={cross_track:+.3f} m  "
        f"he={math.degrees(heading_error):+6.2f} deg  v={v:+.2f} w={w:+.2f}  "
        f"rx={frames_in} bad={rejected} skipped={skipped}"
    )

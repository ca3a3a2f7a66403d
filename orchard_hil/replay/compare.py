"""Bit-for-bit comparison of the drive commands of two sessions (a log and its re-run).

A re-run with the session's own config must reproduce every logged command exactly: same ticks
(log times), same v and w down to the last bit (``-0.0`` differs from ``0.0``; a null, the log's
form of a non-finite value, equals only a null). :func:`compare_commands` says whether they do and,
if not, where they first part and by how much at most.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Iterable
from dataclasses import dataclass

from orchard_hil.log import LoggedMessage, Session

FIELDS = ("v", "w", "v_raw", "w_raw")
_PACK = struct.Struct("<d").pack


@dataclass(frozen=True)
class CommandComparison:
    """How the ``/control/command`` messages of two sessions compare."""

    count_a: int
    count_b: int
    identical: bool
    first_difference_ns: int | None  # log time of the first tick that differs (or is missing)
    first_difference: str  # what differs there, one line ('' when identical)
    max_abs_difference: dict[str, float]  # per field over the ticks both have [m/s, rad/s]


def _bits(value: object) -> bytes | None:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    return _PACK(float(value))


def _by_tick(messages: Iterable[LoggedMessage]) -> list[tuple[int, dict]]:
    return [(m.t_ns, m.payload) for m in messages if isinstance(m.payload, dict)]


def compare_command_lists(a: list[tuple[int, dict]], b: list[tuple[int, dict]]) -> CommandComparison:
    """Compare two command sequences of (log time [ns], payload) in order (pure)."""
    first_ns: int | None = None
    first = ""
    worst = dict.fromkeys(FIELDS, 0.0)
    for (ta, pa), (tb, pb) in zip(a, b):
        if ta != tb and first_ns is None:
            first_ns, first = min(ta, tb), f"tick times differ: {ta} ns vs {tb} ns"
        for name in FIELDS:
            va, vb = pa.get(name), pb.get(name)
            if (_bits(va) != _bits(vb) or (_bits(va) is None and va != vb)) and first_ns is None:
                first_ns, first = ta, f"{name}: {va!r} vs {vb!r}"
            if isinstance(va, (int, float)) and isinstance(vb, (int, float)) and math.isfinite(va - vb):
                worst[name] = max(worst[name], abs(va - vb))
    if first_ns is None and len(a) != len(b):
        longer = a if len(a) > len(b) else b
        first_ns, first = longer[min(len(a), len(b))][0], f"{len(a)} commands vs {len(b)}"
    return CommandComparison(
        count_a=len(a),
        count_b=len(b),
        identical=first_ns is None,
        first_difference_ns=first_ns,
        first_difference=first,
        max_abs_difference=worst,
    )


def compare_commands(a: Session, b: Session) -> CommandComparison:
    """Compare the ``/control/command`` messages of two sessions tick by tick, bit for bit."""
    return compare_command_lists(
        _by_tick(a.iter_messages("/control/command")), _by_tick(b.iter_messages("/control/command"))
    )


def format_command_comparison(c: CommandComparison, labels: tuple[str, str] = ("logged", "re-run")) -> str:
    """One or two lines for a person."""
    if c.identical:
        return f"commands identical bit for bit: {c.count_a} {labels[0]} = {c.count_b} {labels[1]}"
    worst = ", ".join(f"{k} {v:.3g}" for k, v in c.max_abs_difference.items())
    return (
        f"commands differ: {c.count_a} {labels[0]} vs {c.count_b} {labels[1]}; first at "
        f"{c.first_difference_ns} ns ({c.first_difference})\n  largest differences: {worst}"
    )


#: what an open-loop re-run is, said wherever its results are shown
OPEN_LOOP_NOTE = (
    "open loop: the logged measurements went through the other config's tick, the robot's motion is the "
    "recorded one. This shows what would have been commanded, not how the robot would have tracked: "
    "tracking metrics of an open-loop re-run are not shown (replay --what-if OTHER.toml re-simulates the "
    "closed loop)."
)

#: the figures of the commands alone (what an open-loop re-run can tell), name -> unit
COMMAND_FIGURES = {
    "commands": "",
    "peak_v": "m/s",
    "peak_w": "rad/s",
    "chatter_v": "m/s^2",
    "chatter_w": "rad/s^2",
}


def commanded_figures(metrics: dict[str, float | None]) -> dict[str, float | None]:
    """The command-only figures of a report's flat metrics (``report.metric_values``)."""
    return {k: metrics.get(k) for k in COMMAND_FIGURES}


def format_commanded(
    a: dict[str, float | None], b: dict[str, float | None], labels: tuple[str, str] = ("logged", "re-run")
) -> str:
    """What the two configs commanded, side by side (command figures only: the motion is the log's)."""
    width = max(len(k) for k in COMMAND_FIGURES) + 2
    lines = [f"{'commanded':<{width}}{labels[0]:>14}{labels[1]:>14}"]
    for name, unit in COMMAND_FIGURES.items():
        x, y = a.get(name), b.get(name)
        cells = ["n/a" if v is None or not math.isfinite(v) else f"{v:.4g}" for v in (x, y)]
        lines.append(f"{name:<{width}}{cells[0]:>14}{cells[1]:>14}  {unit}".rstrip())
    return "\n".join(lines)

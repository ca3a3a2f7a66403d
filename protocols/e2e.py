"""End-to-end sequence checking of the 4-bit rolling counter, in the spirit of AUTOSAR E2E profile 2.

A sender increments a per-CAN-id counter modulo 16 for every frame it sends. The receiver compares
each frame's counter with the last one it saw on that id (SPEC.md section 2.2):

============  ==========================  ==================================================
delta (mod 16)  verdict                   meaning / what a receiver does with the data
============  ==========================  ==================================================
(first)       ``FIRST``                   first frame of this id since start/reset: use it
0             ``REPEATED``                the same frame again: drop it
1             ``OK``                      the next frame: use it
2..max_delta  ``LOST``                    delta - 1 frames were lost in between: use it
other         ``WRONG_SEQUENCE``          too far ahead or behind (reordered, sender reset):
                                          drop it; the tracker resynchronises on it, so the
                                          next frame of a restarted sender is ``OK`` again
============  ==========================  ==================================================

The tracker is pure: no clock, no I/O. Stale data (no frame for too long) is the job of the
receiver's timeouts, not of the counter.

>>> t = E2ETracker()
>>> [t.check(0x20, c).name for c in (5, 6, 6, 9, 2)]
['FIRST', 'OK', 'REPEATED', 'LOST', 'WRONG_SEQUENCE']
"""

from __future__ import annotations

import enum

COUNTER_MODULO = 16
#: Largest counter step accepted as "frames lost" rather than "wrong sequence" (AUTOSAR MaxDeltaCounter).
DEFAULT_MAX_DELTA = 7


class E2EVerdict(enum.Enum):
    OK = "ok"
    REPEATED = "repeated"
    LOST = "lost"
    WRONG_SEQUENCE = "wrong_sequence"
    FIRST = "first"

    __hash__ = object.__hash__  # identity hash in C: verdicts key dicts (the tracker's cells, link counts)

    @property
    def fresh(self) -> bool:
        """True when the frame carries new data a receiver should act on."""
        return self in (E2EVerdict.OK, E2EVerdict.LOST, E2EVerdict.FIRST)


class E2ETracker:
    """Per-CAN-id rolling counter check; ``counts`` tallies every verdict returned."""

    def __init__(self, max_delta: int = DEFAULT_MAX_DELTA) -> None:
        if not 1 <= max_delta < COUNTER_MODULO:
            raise ValueError(f"max_delta must be in [1, {COUNTER_MODULO - 1}], got {max_delta}")
        self._max_delta = max_delta
        step = [
            E2EVerdict.REPEATED
            if d == 0
            else E2EVerdict.OK
            if d == 1
            else E2EVerdict.LOST
            if d <= max_delta
            else E2EVerdict.WRONG_SEQUENCE
            for d in range(COUNTER_MODULO)
        ]
        # one counting cell per verdict, so that a check adds to a list item, not to a dict entry
        self._cells: dict[E2EVerdict, list[int]] = {v: [0] for v in E2EVerdict}
        # _rows[last][counter]: the verdict of ``counter`` on an id whose last counter was ``last``,
        # and the cell that counts it
        self._rows = tuple(
            tuple(
                (step[(c - last) % COUNTER_MODULO], self._cells[step[(c - last) % COUNTER_MODULO]])
                for c in range(COUNTER_MODULO)
            )
            for last in range(COUNTER_MODULO)
        )
        self._first = (E2EVerdict.FIRST, self._cells[E2EVerdict.FIRST])
        # CAN id -> the row of its last counter
        self._row: dict[int, tuple[tuple[E2EVerdict, list[int]], ...]] = {}

    @property
    def counts(self) -> dict[E2EVerdict, int]:
        """How many times each verdict was returned since construction or :meth:`reset` (a copy)."""
        return {v: cell[0] for v, cell in self._cells.items()}

    @property
    def max_delta(self) -> int:
        """Largest counter step still ``LOST`` rather than ``WRONG_SEQUENCE`` (fixed at construction)."""
        return self._max_delta

    def check(self, can_id: int, counter: int) -> E2EVerdict:
        rows = self._row
        try:  # a counter in [-16, 16) indexes a row as counter % 16 does; any other one is reduced
            verdict, cell = rows[can_id][counter]
        except KeyError:
            counter %= COUNTER_MODULO
            verdict, cell = self._first
        except IndexError:
            return self.check(can_id, counter % COUNTER_MODULO)
        rows[can_id] = self._rows[counter]
        cell[0] += 1
        return verdict

    def reset(self) -> None:
        """Forget every id's last counter and zero the counts (e.g. after the link reconnects)."""
        self._row.clear()
        for cell in self._cells.values():
            cell[0] = 0


def frames_lost(previous: int, counter: int) -> int:
    """How many frames a ``LOST`` verdict from ``previous`` to ``counter`` stands for."""
    return (counter - previous) % COUNTER_MODULO - 1


__all__ = ["COUNTER_MODULO", "DEFAULT_MAX_DELTA", "E2ETracker", "E2EVerdict", "frames_lost"]

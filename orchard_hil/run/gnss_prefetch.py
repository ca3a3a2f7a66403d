"""NMEA parsed while the loop waits for its next tick, fused by the tick as if parsed inside it.

A GNSS epoch (RMC, GGA, GST, HDT) costs ~0.4 ms of pynmeagps on the shared 2-core machine
(``benchmarks/bench_gnss_tick.py``); parsed inside the tick whose read brought it, that tick is
longer than a 1 kHz period. The live loop sleeps most of each period, so it parses a chunk that
arrives during that wait a line at a time while enough of the wait is left (:meth:`GnssPrefetch.step`,
on the loop thread: no other thread takes the GIL for it), keeps the chunk for the next tick's
inputs, and the tick's ``feed`` of that chunk parses only what is left of it. The fusion stays in
the tick. A chunk the wait did not finish (a whole epoch in one read at 1 kHz: ~0.5 ms of wait a
period) is not given to the next tick with its rest to parse: it and every chunk after it wait for
the next waits (``[gnss] idle_parse_hold``, 10 ms at most after it arrived, then a tick takes it
as it is), and go into the inputs of the tick after the wait that finished it. Its observations are
then fused a few ms later, stamped with its arrival time as ever: the estimator applies a
measurement that late at its own time (``orchard_hil.estimation.estimator``), as a 100 Hz loop
does with one that arrived just after a tick.

The decoder sees the same bytes in the same order either way (the prefetched chunks are the first
of the next tick's GNSS chunks, fed in order; nothing is prefetched while the tick holds GNSS data
back for its time base, Eq. D17), and its observations depend on the time they are stamped with
only through their ``t`` field, set to the time the tick applies them at. So a tick fed a
prefetched chunk returns exactly what a tick that parses it would: ``replay --rerun``, which
parses every chunk inside the tick it was logged with (a held chunk is logged with the tick that
takes it), reproduces every command bit for bit.
"""

from __future__ import annotations

import dataclasses
from collections import deque
from collections.abc import Iterable

from orchard_hil.estimation.interfaces import GnssSource
from orchard_hil.estimation.observations import GnssObservation


class _Pending:
    """A chunk handed to :meth:`GnssPrefetch.add`: how much of it is parsed, and the result so far."""

    __slots__ = ("data", "done", "observations", "t")

    def __init__(self, data: bytes, t: float) -> None:
        self.data = data
        self.t = t
        self.done = 0  # bytes of ``data`` fed to the decoder
        self.observations: list[GnssObservation] = []


class GnssPrefetch:
    """A :class:`GnssSource` around another one. Chunks given to :meth:`add` are parsed a line at a
    time by :meth:`step` while the loop waits; the tick's :meth:`feed` of such a chunk (the chunks
    are fed in the order they were added, before any other) parses what is left of it and returns
    all its observations. Any other chunk is parsed by ``feed`` as the wrapped source does.

    A chunk parsed in pieces gives what it gives whole: the decoder's lines are what lies between
    two LFs however the bytes are split (``orchard_hil.estimation.gnss_input``), and every piece is
    stamped with the chunk's arrival time."""

    def __init__(self, inner: GnssSource) -> None:
        self.inner = inner
        self._pending: deque[_Pending] = deque()
        self.lines_ahead = 0  # lines parsed while the loop waited
        self.chunks_ahead = 0  # chunks parsed whole before their tick
        self.chunks_in_tick = 0  # chunks (or their rest) parsed inside the tick

    @property
    def unparsed(self) -> bool:
        """Whether an added chunk still has bytes to parse."""
        return bool(self._pending) and self._pending[-1].done < len(self._pending[-1].data)

    @property
    def parsed(self) -> int:
        """How many of the added chunks, oldest first, are wholly parsed (the ones a tick can take
        without parsing; the rest may wait for the next wait, ``[gnss] idle_parse_hold``)."""
        n = 0
        for p in self._pending:
            if p.done < len(p.data):
                break
            n += 1
        return n

    def add(self, data: bytes, t_arrival: float) -> None:
        """A chunk the next tick will feed, to be parsed ahead by :meth:`step`."""
        self._pending.append(_Pending(data, t_arrival))

    def step(self) -> bool:
        """Parse the next line (up to and with its LF, or the partial rest) of the oldest added chunk
        not fully parsed; False when there is none."""
        for p in self._pending:
            n = len(p.data)
            if p.done < n:
                end = p.data.find(b"\n", p.done)
                end = n if end < 0 else end + 1
                p.observations += self.inner.feed(p.data[p.done : end], p.t)
                p.done = end
                self.lines_ahead += 1
                if end == n:
                    self.chunks_ahead += 1
                return True
        return False

    def feed(self, chunk: bytes, t_arrival: float, /) -> Iterable[GnssObservation]:
        if not self._pending:
            self.chunks_in_tick += 1
            return self.inner.feed(chunk, t_arrival)
        p = self._pending.popleft()
        if p.data is not chunk and p.data != chunk:
            # the loop feeds the added chunks first and in order: anything else would parse bytes
            # out of their order, so it is a bug, never a receiver's fault
            raise RuntimeError("GNSS chunk fed out of the order it was added in")
        observations = p.observations
        if p.done < len(p.data):
            self.chunks_in_tick += 1
            observations += self.inner.feed(p.data[p.done :], p.t)
        if p.t == t_arrival:
            return observations
        return [dataclasses.replace(o, t=t_arrival) for o in observations]

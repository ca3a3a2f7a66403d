"""Wire faults between the chassis and the host: lost frames, flipped bits, delay, a disconnect.

Pure and seeded: the clock is passed in, every draw comes from the Generator given. The server
applies them to each frame in both directions; the chassis-side faults (reboot) and the GNSS
outages live in the World, on the same config (:class:`emulator.config.FaultConfig`).
"""

from __future__ import annotations

import heapq
import itertools
from collections import Counter
from typing import Generic, TypeVar

import numpy as np

from emulator.config import FaultConfig, in_window
from protocols.messages import Control, ControlAction, Message

T = TypeVar("T")


class WireFaults:
    """Decides the fate of each frame. ``counts`` tallies what was done: ``dropped``,
    ``corrupted`` (frames with at least one flipped bit), ``disconnected``."""

    def __init__(self, config: FaultConfig, rng: np.random.Generator) -> None:
        self.config = config
        self._rng = rng
        self.counts: Counter[str] = Counter()

    @property
    def active(self) -> bool:
        """False when no wire fault is configured (the server can skip the work)."""
        c = self.config
        return bool(c.drop_probability or c.corrupt_rate or c.latency or c.disconnect or c.lose_enables)

    def passes_host(self, t: float, message: Message) -> bool:
        """Whether a host frame sent at ``t`` [s] gets through: as :meth:`passes`, and not one of the
        first ``lose_enables`` ENABLEs (counted as ``enables_lost``)."""
        if (
            isinstance(message, Control)
            and message.action == ControlAction.ENABLE
            and self.counts["enables_lost"] < self.config.lose_enables
        ):
            self.counts["enables_lost"] += 1
            return False
        return self.passes(t)

    def passes(self, t: float) -> bool:
        """Whether a frame sent at ``t`` [s] gets through: not in the disconnect window, not lost."""
        if in_window(t, self.config.disconnect):
            self.counts["disconnected"] += 1
            return False
        if self.config.drop_probability and self._rng.random() < self.config.drop_probability:
            self.counts["dropped"] += 1
            return False
        return True

    def corrupt(self, data: bytes) -> bytes:
        """``data`` with one random bit flipped in each byte hit (probability ``corrupt_rate`` per byte)."""
        rate = self.config.corrupt_rate
        if not rate or not data:
            return data
        hit = self._rng.random(len(data)) < rate
        if not hit.any():
            return data
        bits = self._rng.integers(0, 8, size=len(data))
        raw = np.frombuffer(data, dtype=np.uint8).copy()
        raw[hit] ^= np.uint8(1) << bits[hit].astype(np.uint8)
        self.counts["corrupted"] += 1
        return raw.tobytes()


class DelayLine(Generic[T]):
    """Items released in order once their due time [s] is reached (the added latency)."""

    def __init__(self) -> None:
        self._heap: list[tuple[float, int, T]] = []
        self._order = itertools.count()

    def push(self, t_due: float, item: T) -> None:
        """Hold ``item`` until ``t_due`` [s]."""
        heapq.heappush(self._heap, (t_due, next(self._order), item))

    def pop_due(self, t: float) -> list[T]:
        """Every item due by ``t`` [s], oldest first."""
        out: list[T] = []
        while self._heap and self._heap[0][0] <= t:
            out.append(heapq.heappop(self._heap)[2])
        return out

    def __len__(self) -> int:
        return len(self._heap)

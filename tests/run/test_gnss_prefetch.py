"""GNSS chunks parsed ahead of their tick (GnssPrefetch) give what the tick's own parse gives."""

from __future__ import annotations

import os
import random
import threading
from pathlib import Path

import pytest

from orchard_hil.estimation.gnss_input import GnssInput
from orchard_hil.estimation.observations import GnssObservation
from orchard_hil.run.gnss_port import Chunk, GnssPort, GnssPortConfig
from orchard_hil.run.gnss_prefetch import GnssPrefetch
from orchard_hil.run.session import hand_over

DATA = Path(__file__).resolve().parent.parent / "data" / "nmea"
LOGS = sorted(p for p in DATA.glob("*.log"))


def chunks_of(data: bytes, seed: int) -> list[tuple[bytes, float]]:
    rng = random.Random(seed)
    out, i, t = [], 0, 0.0
    while i < len(data):
        n = rng.randint(1, 400)
        out.append((data[i : i + n], t))
        i, t = i + n, t + 0.01
    return out


@pytest.mark.parametrize("log", LOGS, ids=lambda p: p.name)
def test_prefetched_chunks_parse_as_in_the_tick(log: Path) -> None:
    data = log.read_bytes()
    rng = random.Random(3)
    whole, ahead = GnssInput(), GnssPrefetch(GnssInput())
    expected: list[GnssObservation] = []
    got: list[GnssObservation] = []
    for k, (chunk, t) in enumerate(chunks_of(data, 5)):
        expected += whole.feed(chunk, t + 0.002 * (k % 3))
        if k % 4:  # three chunks in four are handed over early and partly (or wholly) parsed
            ahead.add(chunk, t)
            for _ in range(rng.randint(0, 6)):
                ahead.step()
        got += ahead.feed(chunk, t + 0.002 * (k % 3))  # restamped when the tick applies it later
    assert got == expected
    assert isinstance(ahead.inner, GnssInput)
    assert ahead.inner.counters() == whole.counters()
    assert ahead.lines_ahead > 0 and ahead.chunks_ahead > 0 and ahead.chunks_in_tick > 0


def test_a_chunk_fed_out_of_order_is_refused() -> None:
    ahead = GnssPrefetch(GnssInput())
    ahead.add(b"$GNHDT,359.227,T*23\r\n", 1.0)
    with pytest.raises(RuntimeError, match="out of the order"):
        ahead.feed(b"$GNHDT,1.0,T*00\r\n", 1.0)


def test_the_port_wakes_a_waiting_loop_when_bytes_arrive() -> None:
    master, slave = os.openpty()
    port = GnssPort(GnssPortConfig(port=os.ttyname(slave), exclusive=False))
    try:
        assert not port.wait(0.05) and not port.ready
        writer = threading.Timer(0.05, os.write, (master, b"$GNHDT,359.227,T*23\r\n"))
        writer.start()
        assert port.wait(5.0) and port.ready
        writer.join()
        chunks = port.poll()
        assert b"".join(c.data for c in chunks).startswith(b"$GNHDT")
        assert not port.ready
    finally:
        port.close()
        os.close(master)
        os.close(slave)


def test_parsed_counts_the_added_chunks_wholly_parsed_oldest_first() -> None:
    ahead = GnssPrefetch(GnssInput())
    ahead.add(b"$GNHDT,359.227,T*23\r\n$GNHDT,359.227,T*23\r\n", 1.0)
    ahead.add(b"$GNHDT,359.2", 1.1)
    assert ahead.parsed == 0 and ahead.unparsed
    assert ahead.step() and ahead.parsed == 0  # one of the first chunk's two lines
    assert ahead.step() and ahead.parsed == 1
    assert ahead.step() and ahead.parsed == 2 and not ahead.unparsed  # a partial line is fed too
    assert not ahead.step()
    assert [o.heading_deg for o in ahead.feed(b"$GNHDT,359.227,T*23\r\n$GNHDT,359.227,T*23\r\n", 1.0)] == [
        359.227,
        359.227,
    ]
    assert ahead.parsed == 1


def test_the_hand_over_holds_a_chunk_the_wait_did_not_finish_for_at_most_the_hold() -> None:
    """``[gnss] idle_parse_hold``: a chunk not wholly parsed waits, with every chunk after it and those
    polled since, in order, while it arrived less than the hold ago; else, with the tick holding GNSS
    data back (Eq. D17), or with nothing unparsed, the tick takes everything, in order."""
    a, b, c = Chunk(10.000, b"a"), Chunk(10.001, b"b"), Chunk(10.002, b"c")
    polled = [Chunk(10.003, b"d")]
    hold = 0.01
    # b not wholly parsed, 2 ms old: the tick takes a; b, c and the polled d wait
    assert hand_over([a, b, c], 1, polled, hold, 10.003, False) == ([a], [b, c, *polled])
    # b older than the hold: the tick takes everything as it is
    assert hand_over([a, b, c], 1, polled, hold, 10.0115, False) == ([a, b, c, *polled], [])
    # everything parsed: nothing waits
    assert hand_over([a, b, c], 3, polled, hold, 10.003, False) == ([a, b, c, *polled], [])
    # the tick holds GNSS data back for its time base: nothing waits behind the tick's own hold
    assert hand_over([a, b, c], 1, polled, hold, 10.003, True) == ([a, b, c, *polled], [])
    # hold 0 never holds; nothing prefetched, nothing held
    assert hand_over([a, b, c], 0, polled, 0.0, 10.000, False) == ([a, b, c, *polled], [])
    assert hand_over([], 0, polled, hold, 10.003, False) == (polled, [])
    # the first chunk unparsed: the tick takes no GNSS data this time
    assert hand_over([a, b], 0, [], hold, 10.005, False) == ([], [a, b])

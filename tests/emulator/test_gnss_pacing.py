"""The emulated receiver's line rate (``[emulator.gnss] baud``): an epoch's bytes leave spread over
the time 8N1 at that rate takes (ten bits a byte), in emulator time exactly and through a real pty
in real time; 0 (the default) keeps one write per epoch."""

from __future__ import annotations

import dataclasses
import math
import os
import select
import threading
import time
import tty
from pathlib import Path

import numpy as np
import pytest

from emulator.config import DatumConfig, EmulatorConfig, FaultConfig, GnssConfig, load_emulator_config
from emulator.gnss import GnssReceiver
from emulator.server import EmulatorServer, coalesce
from protocols.configfile import ConfigError


def receiver(config: GnssConfig, faults: FaultConfig = FaultConfig(), seed: int = 3) -> GnssReceiver:
    return GnssReceiver(config, DatumConfig(), faults, np.random.default_rng(seed))


def drive(gnss: GnssReceiver, seconds: float, step: float) -> list[tuple[float, bytes]]:
    """``poll`` every ``step`` [s] of emulator time on a straight 0.5 m/s drive: (t, bytes) per call."""
    out = []
    for k in range(1, round(seconds / step) + 1):
        t = k * step
        for data in gnss.poll(t, 0.5 * t, 0.0, 0.0, 0.5):
            out.append((t, data))
    return out


def test_baud_zero_is_one_write_per_epoch_and_the_default() -> None:
    assert GnssConfig().baud == 0
    polls = drive(receiver(GnssConfig()), 1.0, 0.001)
    assert len(polls) == 10
    assert all(data.startswith(b"$GNRMC") and data.endswith(b"\r\n") for _, data in polls)


@pytest.mark.parametrize("baud", [115_200, 38_400])
def test_paced_epoch_leaves_at_baud_over_10_bytes_per_second_in_emulator_time(baud: int) -> None:
    burst = b"".join(d for _, d in drive(receiver(GnssConfig()), 1.0, 0.001))
    gnss = receiver(GnssConfig(baud=baud))
    polls = drive(gnss, 1.0 + 0.2, 0.001)
    # the same bytes in the same order, only spread out (same seed: the same noise draws)
    assert b"".join(d for _, d in polls)[: len(burst)] == burst
    rate = baud / 10.0
    sizes = [len(p) for p in burst.replace(b"\r\n$GNRMC", b"\r\n\0$GNRMC").split(b"\0")]
    assert sum(sizes) == len(burst) and len(sizes) == 10
    # bytes out by each poll: floor((t - t_epoch) * rate) of the epoch on the line, no more, no less
    delivered, start = 0, 0
    for i, size in enumerate(sizes):
        t_epoch = (i + 1) * 0.1
        for t, data in polls:
            if t_epoch - 1e-9 <= t < t_epoch + size / rate + 0.001:
                expected = min(size, math.floor((t - t_epoch) * rate + 1e-9))
                delivered += len(data)
                assert delivered - start == expected, (i, t)
        assert delivered - start == size
        start = delivered
    assert gnss.dropped_epochs == 0 and gnss.epochs == 12


def test_an_epoch_due_while_the_line_is_busy_is_dropped_and_counted(caplog: pytest.LogCaptureFixture) -> None:
    gnss = receiver(GnssConfig(baud=4800))  # 480 B/s: a ~300 B epoch takes ~0.6 s, epochs every 0.1 s
    with caplog.at_level("WARNING", logger="emulator.gnss"):
        polls = drive(gnss, 2.0, 0.001)
    assert len(caplog.records) == 1 and "dropped" in caplog.records[0].getMessage()
    data = b"".join(d for _, d in polls)
    assert gnss.dropped_epochs >= 10 and gnss.epochs + gnss.dropped_epochs == 20
    # what does go out is whole epochs, back to back (an epoch is never cut by the next)
    assert data.count(b"$GNRMC") == gnss.epochs
    sentences = data.split(b"\r\n")
    assert all(s.startswith(b"$GN") for s in sentences[:-1])


def test_silent_outage_sends_nothing_when_paced() -> None:
    faults = FaultConfig(gnss_outage=(0.25, 0.65))
    gnss = receiver(GnssConfig(baud=115_200), faults)
    polls = drive(gnss, 1.0, 0.001)
    assert gnss.silent_epochs == 4 and gnss.epochs == 6
    assert not [t for t, _ in polls if 0.3 < t < 0.7]


def test_baud_is_checked_with_its_unit(tmp_path: Path) -> None:
    path = tmp_path / "bad.toml"
    path.write_text("[emulator.gnss]\nbaud = -1\n")
    with pytest.raises(ConfigError, match=r"^emulator\.gnss\.baud: must be in \[0, 1e8\] \[Bd\], got -1$"):
        load_emulator_config(path)


def epoch_spans(server: EmulatorServer, seconds: float) -> list[tuple[float, int, int]]:
    """Serve ``seconds`` in a thread, read the GNSS pty as a host does: per epoch (the reads with
    less than 30 ms between them), the time from its first byte's read to its last's [s],
    its size, and how many reads brought it."""
    assert server.gnss is not None
    fd = os.open(server.gnss.path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
    tty.setraw(fd)
    reads: list[tuple[float, bytes]] = []
    done = threading.Event()

    def serve() -> None:
        try:
            server.run(duration=seconds)
        finally:
            done.set()

    thread = threading.Thread(target=serve, name="emulator")
    thread.start()
    try:
        while not done.is_set():
            ready, _, _ = select.select([fd], [], [], 0.05)
            if ready:
                reads.append((time.monotonic(), os.read(fd, 4096)))
    finally:
        thread.join(timeout=10.0)
        os.close(fd)
    spans: list[tuple[float, int, int]] = []
    current: list[tuple[float, bytes]] = []
    for t, data in reads:
        if current and t - current[-1][0] > 0.03:  # the line idle between epochs (~65 ms at 115200)
            spans.append((current[-1][0] - current[0][0], sum(len(d) for _, d in current), len(current)))
            current = []
        current.append((t, data))
    return spans[1:]  # the first may have started before the port was open


def server_config(baud: int) -> EmulatorConfig:
    base = EmulatorConfig()
    return dataclasses.replace(base, gnss=dataclasses.replace(base.gnss, baud=baud))


def test_real_pty_carries_an_epoch_over_the_time_its_baud_rate_gives() -> None:
    """At 115200 Bd an epoch of n bytes reaches the host over (n - 1) / 11520 s (~21 ms for the
    246 bytes of a standstill epoch): the median over the epochs of the time from its first read to
    its last within 15 % of that (the emulator ticks at 500 Hz: 2 ms; a stall of the shared machine
    can bunch one epoch, the median leaves it out), in many reads. At 0 Bd an epoch comes at once."""
    with EmulatorServer(server_config(115_200)) as server:
        paced = epoch_spans(server, 0.8)
    assert len(paced) >= 5, paced
    assert all(size > 200 for _, size, _ in paced), paced
    spans = sorted(span / ((size - 1) / 11_520.0) for span, size, _ in paced)
    assert abs(spans[len(spans) // 2] - 1.0) <= 0.15, paced
    assert sorted(pieces for _, _, pieces in paced)[len(paced) // 2] >= 6, paced
    with EmulatorServer(server_config(0)) as server:
        burst = epoch_spans(server, 0.8)
    assert len(burst) >= 5, burst
    assert sorted(span for span, _, _ in burst)[len(burst) // 2] < 0.002, burst
    assert sorted(pieces for _, _, pieces in burst)[len(burst) // 2] == 1, burst


def test_the_server_sends_every_piece_of_the_paced_line_in_order() -> None:
    """The world polls the receiver per physics substep, so one server tick can carry several
    pieces: all go out (only whole epochs, ``bytes``, are coalesced to the newest)."""
    gnss = receiver(GnssConfig(baud=115_200))
    pieces = [d for _, d in drive(gnss, 0.2, 0.001)]
    kept, left_out = coalesce([*pieces, b"old epoch", b"new epoch"])
    assert left_out == 1 and kept == [*pieces, b"new epoch"]

"""Two processes exchange commands and telemetry at 1 kHz: over a real pty, COBS frames through
pyserial and CAN frames through python-can's slcan interface on an emulated adapter; over TCP on
127.0.0.1, CAN frames through python-can's socketcand interface.

The suite runs 3 s per transport; ``python3 -m protocols.link.soak`` runs the same exchange for
10 s (see benchmarks/bench_link.py for the figure)."""

from __future__ import annotations

import json
import queue
import subprocess
import sys
import threading
from collections.abc import Iterable

import pytest

from protocols.link import LinkConfig, open_link
from protocols.link.soak import chassis_messages, host_messages, run_soak

RATE = 1000.0  # [Hz]
DURATION = 3.0  # [s]


def _lines_into(stream: Iterable[str] | None, lines: queue.Queue[str]) -> None:
    assert stream is not None
    for s in stream:
        lines.put(s.strip())


@pytest.fixture
def chassis_process():
    """Start the chassis-side soak peer; yields (port string, queue of its stdout lines)."""
    procs = []

    def start(kind):
        proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "protocols.link.soak",
                "serve",
                "--kind",
                kind,
                "--rate",
                str(RATE),
                "--duration",
                str(DURATION),
                "--start-timeout",
                "20",
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        procs.append(proc)
        lines: queue.Queue[str] = queue.Queue()
        threading.Thread(target=_lines_into, args=(proc.stdout, lines), daemon=True).start()
        first = lines.get(timeout=20)
        assert first.startswith("port: "), first
        assert lines.get(timeout=20) == "ready"
        return first.removeprefix("port: "), lines, proc

    try:
        yield start
    finally:
        for proc in procs:
            if proc.poll() is None:
                proc.terminate()
                try:
                    proc.wait(timeout=5)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()


@pytest.mark.realtime
@pytest.mark.parametrize("kind", ["serial", "slcan", "socketcand"])
def test_two_processes_lose_nothing_at_1khz(kind, chassis_process):
    port, lines, proc = chassis_process(kind)
    ticks = int(RATE * DURATION)
    with open_link(port, config=LinkConfig(write_timeout=0.2)) as link:
        host = run_soak(link, host_messages, chassis_messages, rate=RATE, ticks=ticks, drain=10.0)
    chassis = json.loads(lines.get(timeout=30))
    assert proc.wait(timeout=10) == 0

    assert host.sent == ticks and chassis["sent"] == host.expected
    assert (host.received, host.mismatched) == (host.expected, 0)
    assert (chassis["received"], chassis["mismatched"]) == (chassis["expected"], 0) == (ticks, 0)
    for e2e in (host.e2e, chassis["e2e"]):
        assert set(e2e) <= {"first", "ok"}  # no lost, repeated or out-of-order frame
    assert host.rejected == {} and chassis["rejected"] == {}
    assert host.tx_dropped == {} and chassis["tx_dropped"] == {}

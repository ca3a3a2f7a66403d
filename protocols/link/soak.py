"""Two-process link soak: each side streams its messages at a fixed rate and checks every frame the
other sent arrived, in order, with the right content.

Chassis side (prints its port string, ``ready``, and at the end one JSON line)::

    python3 -m protocols.link.soak serve --kind serial|slcan|socketcand --rate 1000 --duration 10

Host side (against that port, or a real chassis-side soak peer)::

    python3 -m protocols.link.soak host --port /dev/pts/7 --rate 1000 --duration 10

With ``serve --echo`` the chassis instead answers every DriveCommand with a Status carrying the
command's counter, until terminated (round-trip measurements, benchmarks/bench_link.py).

The chassis starts streaming telemetry when the first command arrives. Each tick the host sends
one DriveCommand; the chassis one WheelOdometry and one Imu, and a Status every 10th tick. The
receiver knows the sender's sequence, so a frame lost, repeated, reordered or altered is counted.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass, field

from protocols import codec
from protocols.link.base import Link, Received
from protocols.messages import ChassisMode, DriveCommand, FaultBits, Imu, Message, Status, WheelOdometry

#: the messages one side sends at tick i
MessagesAt = Callable[[int], Sequence[Message]]

STATUS_EVERY = 10  # [ticks]


def host_messages(i: int) -> list[Message]:
    """What the host sends on tick ``i``."""
    return [DriveCommand(v=((i % 400) - 200) * 0.01, w=((i % 300) - 150) * 0.01)]


def chassis_messages(i: int) -> list[Message]:
    """What the chassis sends on tick ``i``."""
    out: list[Message] = [
        WheelOdometry(v_left=((i % 500) - 250) * 0.01, v_right=((i % 450) - 225) * 0.01),
        Imu(
            yaw_rate=((i % 200) - 100) * 0.01,
            accel_x=((i % 160) - 80) * 0.05,
            accel_y=((i % 120) - 60) * 0.05,
        ),
    ]
    if i % STATUS_EVERY == 0:
        out.append(
            Status(
                mode=ChassisMode.ENABLED,
                faults=FaultBits.NONE,
                battery_voltage=24.0 + (i % 40) * 0.05,
                last_command_counter=i % 16,
            )
        )
    return out


def _on_wire(message: Message) -> Message:
    """The message as the receiver sees it (quantized by the DBC's scaling)."""
    return codec.decode(*codec.encode(message, 0))[0]


@dataclass
class SoakResult:
    """Counts from one side of a soak: what it sent, and what it received of the peer's stream."""

    ticks: int = 0
    sent: int = 0
    expected: int = 0
    received: int = 0
    mismatched: int = 0
    duration: float = 0.0  # [s] wall time of the sending phase
    late_ticks: int = 0  # ticks sent more than 5 ms after their slot (machine stalls)
    e2e: dict[str, int] = field(default_factory=dict)
    rejected: dict[str, int] = field(default_factory=dict)
    tx_dropped: dict[str, int] = field(default_factory=dict)

    @property
    def lost(self) -> int:
        return self.expected - self.received


class _Checker:
    """Compares received messages with the peer's known sequence, per message type."""

    def __init__(self, peer_messages: MessagesAt, ticks: int) -> None:
        self._expected: dict[type, list[Message]] = {}
        for i in range(ticks):
            for m in peer_messages(i):
                self._expected.setdefault(type(m), []).append(_on_wire(m))
        self.total = sum(len(v) for v in self._expected.values())
        self._next: dict[type, int] = dict.fromkeys(self._expected, 0)
        self.received = 0
        self.mismatched = 0

    def take(self, messages: Iterable[Received]) -> None:
        for r in messages:
            kind = type(r.message)
            seq = self._expected.get(kind)
            k = self._next.get(kind, 0)
            if seq is None or k >= len(seq) or r.message != seq[k]:
                self.mismatched += 1
            self._next[kind] = k + 1
            self.received += 1

    @property
    def complete(self) -> bool:
        return self.received >= self.total


def run_soak(
    link: Link,
    own: MessagesAt,
    peer: MessagesAt,
    *,
    rate: float,
    ticks: int,
    drain: float = 5.0,
    wait_first: float | None = None,
) -> SoakResult:
    """Send ``own(i)`` for ``ticks`` ticks at ``rate`` [Hz] (catching up after stalls), check what
    arrives against ``peer``'s sequence, then keep receiving up to ``drain`` [s] for the rest.
    With ``wait_first`` [s], start only once the peer's first frame arrived (the chassis waits
    for the host)."""
    checker = _Checker(peer, ticks)
    result = SoakResult(ticks=ticks, expected=checker.total)
    if wait_first is not None:
        first = link.recv(wait_first)
        if first is None:
            raise TimeoutError(f"no frame from the peer within {wait_first:g} s")
        checker.take([first])
    period = 1.0 / rate  # [s]
    t0 = time.monotonic()
    for i in range(ticks):
        slot = t0 + i * period
        now = time.monotonic()
        if slot > now:
            time.sleep(slot - now)
        elif now - slot > 0.005:
            result.late_ticks += 1
        for m in own(i):
            link.send(m)
            result.sent += 1
        checker.take(link.poll())
    result.duration = time.monotonic() - t0
    deadline = time.monotonic() + drain
    while not checker.complete and time.monotonic() < deadline:
        r = link.recv(0.05)
        if r is not None:
            checker.take([r])
            checker.take(link.poll())
    counters = link.counters
    result.received, result.mismatched = checker.received, checker.mismatched
    result.e2e, result.rejected, result.tx_dropped = counters.e2e, counters.rejected, counters.tx_dropped
    return result


def echo(link: Link) -> None:
    """Answer each DriveCommand with a Status whose ``last_command_counter`` is its counter."""
    while True:
        r = link.recv(0.5)
        if r is not None and isinstance(r.message, DriveCommand):
            link.send(
                Status(
                    mode=ChassisMode.ENABLED,
                    faults=FaultBits.NONE,
                    battery_voltage=24.0,
                    last_command_counter=r.counter,
                )
            )


def result_json(result: SoakResult) -> str:
    return json.dumps(asdict(result) | {"lost": result.lost}, sort_keys=True)


def main(argv: list[str] | None = None) -> int:
    from protocols.errors import ProtocolError
    from protocols.link import PtyServer, SocketcandServer, open_link, serve_pty, serve_socketcand

    parser = argparse.ArgumentParser(
        prog="python3 -m protocols.link.soak", description=__doc__.split("\n\n")[0]
    )
    sub = parser.add_subparsers(dest="side", required=True)
    serve = sub.add_parser("serve", help="chassis side on a new pty")
    serve.add_argument("--kind", choices=("serial", "slcan", "socketcand"), default="serial")
    serve.add_argument("--echo", action="store_true", help="answer commands until terminated")
    host = sub.add_parser("host", help="host side on a port string")
    host.add_argument("--port", required=True)
    for p in (serve, host):
        p.add_argument("--rate", type=float, default=1000.0, help="[Hz] ticks per second")
        p.add_argument("--duration", type=float, default=10.0, help="[s] sending time")
        p.add_argument("--start-timeout", type=float, default=30.0, help="[s] chassis: wait for the host")
    args = parser.parse_args(argv)
    ticks = int(round(args.rate * args.duration))
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))  # close the pty cleanly
    try:
        if args.side == "serve":
            server: SocketcandServer | PtyServer
            chassis: Link
            if args.kind == "socketcand":
                server = chassis = serve_socketcand()
            else:
                server = serve_pty(args.kind)
                chassis = server.link
            with server:
                print(f"port: {server.port_string}", flush=True)
                print("ready", flush=True)
                if args.echo:
                    echo(chassis)
                result = run_soak(
                    chassis,
                    chassis_messages,
                    host_messages,
                    rate=args.rate,
                    ticks=ticks,
                    wait_first=args.start_timeout,
                )
        else:
            with open_link(args.port) as link:
                result = run_soak(link, host_messages, chassis_messages, rate=args.rate, ticks=ticks)
    except (ProtocolError, TimeoutError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    print(result_json(result), flush=True)
    return 0 if result.lost == 0 and result.mismatched == 0 else 1


if __name__ == "__main__":
    sys.exit(main())

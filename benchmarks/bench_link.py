"""Link round-trip latency and throughput over a pty, serial (COBS) and slcan (python-can), each
against a raw pty echo of the same bytes measured side by side in the same run; then the
two-process 1 kHz soak for serial, slcan and socketcand (TCP on 127.0.0.1).

    python3 benchmarks/bench_link.py [--rounds 2000] [--burst 5000] [--soak 10]

Each peer is a separate process (the chassis: ``python3 -m protocols.link.soak serve --echo``).
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time

import serial

from protocols import codec
from protocols.framing import encode_frame
from protocols.link import LinkConfig, open_link
from protocols.link.slcan_device import SlcanDevice
from protocols.messages import DriveCommand, Status

RAW_ECHO = r"""
import os, select, tty, termios, sys
m, s = os.openpty(); tty.setraw(s, termios.TCSANOW)
print(os.ttyname(s), flush=True)
while True:
    select.select([m], [], [])
    data = os.read(m, 65536)
    while data:
        data = data[os.write(m, data):]
"""


def start(cmd: list[str]) -> tuple[subprocess.Popen, str]:
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True)
    assert proc.stdout is not None
    first = proc.stdout.readline().strip()
    if first.startswith("port: "):
        assert proc.stdout.readline().strip() == "ready"
        first = first.removeprefix("port: ")
    return proc, first


def stop(proc: subprocess.Popen) -> None:
    proc.terminate()
    try:
        proc.wait(timeout=5)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def wire_bytes(kind: str) -> bytes:
    can_id, data = codec.encode(DriveCommand(0.5, 0.1), 0)
    return encode_frame(can_id, data) if kind == "serial" else SlcanDevice().format_frame(can_id, data)


def raw_echo(kind: str, rounds: int, burst: int) -> tuple[list[float], float]:
    """Baseline: pyserial writes the frame's bytes to a pty whose other end echoes them raw."""
    proc, path = start([sys.executable, "-c", RAW_ECHO])
    frame = wire_bytes(kind)
    try:
        with serial.Serial(path, 1_000_000, timeout=2) as port:
            rtts = []
            for _ in range(rounds):
                t0 = time.perf_counter()
                port.write(frame)
                got = port.read(len(frame))
                rtts.append(time.perf_counter() - t0)
                assert got == frame
            t0 = time.perf_counter()
            total = 0
            for _i in range(burst):
                port.write(frame)
                total += len(port.read(port.in_waiting)) if port.in_waiting else 0
            while total < burst * len(frame):
                total += len(port.read(max(1, port.in_waiting)))
            return rtts, burst / (time.perf_counter() - t0)
    finally:
        stop(proc)


def link_echo(kind: str, rounds: int, burst: int) -> tuple[list[float], float]:
    """The link: DriveCommand out, the chassis process answers with a Status (decode, encode)."""
    proc, port = start([sys.executable, "-m", "protocols.link.soak", "serve", "--kind", kind, "--echo"])
    try:
        with open_link(port, config=LinkConfig(write_timeout=0.5)) as link:
            if kind == "slcan":
                time.sleep(0.2)  # let the adapter process the open command before timing starts
            rtts = []
            for i in range(rounds):
                t0 = time.perf_counter()
                link.send(DriveCommand(0.5, 0.1))
                r = link.recv(2.0)
                rtts.append(time.perf_counter() - t0)
                assert (
                    r is not None
                    and isinstance(r.message, Status)
                    and r.message.last_command_counter == i % 16
                )
            t0 = time.perf_counter()
            got = 0
            for _ in range(burst):
                link.send(DriveCommand(0.5, 0.1))
                got += len(link.poll())
            deadline = time.monotonic() + 30
            while got < burst and time.monotonic() < deadline:
                got += 1 if link.recv(1.0) is not None else 0
            rate = burst / (time.perf_counter() - t0)
            assert got == burst, f"{kind}: {got} of {burst} echoes"
            return rtts, rate
    finally:
        stop(proc)


def soak(kind: str, seconds: float) -> dict:
    proc, port = start(
        [
            sys.executable,
            "-m",
            "protocols.link.soak",
            "serve",
            "--kind",
            kind,
            "--rate",
            "1000",
            "--duration",
            str(seconds),
        ]
    )
    try:
        host = subprocess.run(
            [
                sys.executable,
                "-m",
                "protocols.link.soak",
                "host",
                "--port",
                port,
                "--rate",
                "1000",
                "--duration",
                str(seconds),
            ],
            capture_output=True,
            text=True,
            timeout=seconds + 60,
        )
        assert proc.stdout is not None
        chassis = json.loads(proc.stdout.readline())
        return {"host": json.loads(host.stdout.strip().splitlines()[-1]), "chassis": chassis}
    finally:
        stop(proc)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rounds", type=int, default=2000, help="round trips per measurement")
    parser.add_argument("--burst", type=int, default=5000, help="frames per throughput measurement")
    parser.add_argument(
        "--soak", type=float, default=10.0, help="[s] two-process 1 kHz soak per transport (0: skip)"
    )
    args = parser.parse_args()
    print(
        f"{'transport':10} {'what':6} {'rtt median [us]':>16} {'rtt p99 [us]':>13} "
        f"{'echo rate [frames/s]':>21}"
    )
    for kind in ("serial", "slcan"):
        raw_rtt, raw_rate = raw_echo(kind, args.rounds, args.burst)
        link_rtt, link_rate = link_echo(kind, args.rounds, args.burst)
        for what, rtt, rate in (("raw", raw_rtt, raw_rate), ("link", link_rtt, link_rate)):
            p99 = statistics.quantiles(rtt, n=100)[98]
            print(f"{kind:10} {what:6} {statistics.median(rtt) * 1e6:16.0f} {p99 * 1e6:13.0f} {rate:21.0f}")
        print(
            f"{kind:10} ratio  link/raw rtt median "
            f"{statistics.median(link_rtt) / statistics.median(raw_rtt):.2f}x, "
            f"echo rate {link_rate / raw_rate:.2f}x"
        )
    if args.soak > 0:
        for kind in ("serial", "slcan", "socketcand"):
            r = soak(kind, args.soak)
            h, c = r["host"], r["chassis"]
            print(
                f"soak {kind} 1 kHz {args.soak:g} s: host sent {h['sent']} received "
                f"{h['received']}/{h['expected']} "
                f"lost {h['lost']} mismatched {h['mismatched']} e2e {h['e2e']} rejected {h['rejected']} "
                f"tx_dropped {h['tx_dropped']}; chassis sent {c['sent']} received "
                f"{c['received']}/{c['expected']} "
                f"lost {c['lost']} mismatched {c['mismatched']} e2e {c['e2e']} tx_dropped {c['tx_dropped']}"
            )


if __name__ == "__main__":
    main()

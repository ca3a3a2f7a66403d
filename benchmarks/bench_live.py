"""What ``run --live`` adds to a log write: LiveTee.write beside the bare SessionLog.write, same run.

    python3 benchmarks/bench_live.py [--writes 20000] [--repeats 3]

One tick's worth of JSON messages (tick inputs, command, pose, tf, estimate state and quality,
tracking, sliding, loop timing: the payload shapes ``RunSession`` writes) is written over and over, each call
timed with perf_counter_ns (the timer's own cost, measured, is subtracted). Four variants, interleaved per
repeat so a machine stall hits all alike, each on its own temporary MCAP file:

bare            SessionLog.write (the baseline: what every session pays);
live, no viewer LiveTee.write with the server up and nobody subscribed (a set lookup);
live, viewer    a Foxglove WebSocket viewer in another process on 127.0.0.1, subscribed to every
                channel and reading (encoding + the SDK's hand-off to its sender);
live, stuck     the same viewer stopped with SIGSTOP: it reads nothing, the SDK's backlog fills and
                drops; the write must cost no more than with a reading viewer.

Prints the median and p99 per message [us], the ratio of medians to the bare write, the extra per
tick (median extra x the 12 JSON messages a 100 Hz tick writes; its raw ones are not streamed), and what
the viewer received. The viewer is the test client of tests/run/test_live.py.
"""

from __future__ import annotations

import argparse
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from bench_log import _timer_cost as timer_cost

from orchard_hil.log import SessionLog
from orchard_hil.log import schemas as fox
from orchard_hil.log.topics import JSON, TOPICS
from orchard_hil.run.live import LiveTee
from orchard_hil.run.rate import percentile

REPO = Path(__file__).resolve().parent.parent

T0_NS = 1_700_000_000_000_000_000  # [ns]
TICK_NS = 10_000_000  # [ns] 100 Hz
MESSAGES_PER_TICK = 12  # JSON writes of one tick (of the 15.2 bench_tick.py counts, ~3 are raw)

VIEWER = r"""
import signal, socket, sys
sys.path.insert(0, sys.argv[2])
from test_live import FoxgloveClient
client = FoxgloveClient(int(sys.argv[1]))
topics = [t for t in sys.argv[3].split(",")]
client.read_until_advertised(set(topics))
for i, t in enumerate(topics):
    client.subscribe(t, i + 1)
received = 0
def report(*_):
    print(received, flush=True)
    raise SystemExit(0)
signal.signal(signal.SIGTERM, report)
while True:
    try:
        client.message()
        received += 1
    except socket.timeout:
        continue
"""


def tick_messages(k: int) -> list[tuple[str, dict[str, Any]]]:
    t_ns = T0_NS + k * TICK_NS
    x, y, th = 1e-3 * k, 2.0, 0.1
    t = k * TICK_NS * 1e-9
    return [
        (
            "/tick/inputs",
            {
                "t": t,
                "dt": 0.01,
                "odometry": [[t - 0.004, 0.51, 0.49]],
                "imu": [[t - 0.003, 0.1, 0.02, 0.0]],
                "status": [],
                "gnss": [],
                "handshake_ok": True,
                "stop_requested": False,
                "resume_requested": False,
            },
        ),
        ("/control/command", {"v": 0.5 + 1e-6 * k, "w": 0.1, "v_raw": 0.52, "w_raw": 0.11}),
        ("/pose", fox.pose_in_frame(t_ns, x, y, th)),
        ("/tf", fox.frame_transform(t_ns, x, y, th)),
        ("/estimate/state", {"x": x, "y": y, "theta": th, "v": 0.5, "w": 0.1, "gyro_bias": 1e-4}),
        (
            "/estimate/quality",
            {
                "sigma_xy": 0.02,
                "sigma_theta": 0.01,
                "ready": True,
                "stale": [],
                "rejections": {"odometry": 0, "gyro": 1, "gnss": 0},
            },
        ),
        (
            "/control/tracking",
            {
                "x_d": x,
                "y_d": y,
                "theta_d_ref": th,
                "x_e": 0.01,
                "y_e": -0.02,
                "theta_e": 0.003,
                "cross_track": -0.02,
                "along_track": 0.01,
            },
        ),
        (
            "/control/sliding",
            {
                "s1": 0.01,
                "s2": -0.02,
                "s3": 0.003,
                "p1": 1.2,
                "p2": 1.3,
                "p3": 1.1,
                "theta_d": th,
                "dtheta_d": 0.0,
            },
        ),
        ("/loop/timing", {"period": 0.01, "compute": 2e-4, "wake_error": 1e-5, "overruns": 0, "skipped": 0}),
    ]


def timed_writes(sink: Any, n: int, timer: int, offset: int) -> list[int]:
    samples: list[int] = []
    clock = time.perf_counter_ns
    k = offset
    while len(samples) < n:
        batch = tick_messages(k)
        t_ns = T0_NS + k * TICK_NS
        for topic, payload in batch[: n - len(samples)]:
            t0 = clock()
            sink.write(topic, t_ns, payload)
            samples.append(clock() - t0 - timer)
        k += 1
    return samples


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--writes", type=int, default=20_000, help="writes per variant per repeat")
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    timer = timer_cost()  # bench_log's measurement of perf_counter_ns itself
    names = ("bare", "live, no viewer", "live, viewer", "live, stuck")
    samples: dict[str, list[int]] = {n: [] for n in names}
    topics = sorted({t for t, _ in tick_messages(0)})
    all_json = [name for name, t in TOPICS.items() if t.encoding == JSON]
    received: list[int] = []
    sent = 0
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        for r in range(args.repeats):
            with SessionLog(d / f"bare{r}.mcap") as log:
                samples["bare"] += timed_writes(log, args.writes, timer, 0)
            with SessionLog(d / f"quiet{r}.mcap") as log:
                tee = LiveTee(log, port=0)
                try:
                    samples["live, no viewer"] += timed_writes(tee, args.writes, timer, 0)
                finally:
                    tee.close_server()
            with SessionLog(d / f"viewer{r}.mcap") as log:
                tee = LiveTee(log, port=0)
                viewer = subprocess.Popen(
                    [
                        sys.executable,
                        "-c",
                        VIEWER,
                        str(tee.port),
                        str(REPO / "tests" / "run"),
                        ",".join(all_json),
                    ],
                    stdout=subprocess.PIPE,
                    text=True,
                )
                try:
                    for t in topics:
                        if not tee.wait_for_subscriber(t, 30.0):
                            raise SystemExit(f"the viewer did not subscribe to {t} within 30 s")
                    samples["live, viewer"] += timed_writes(tee, args.writes, timer, 0)
                    os.kill(viewer.pid, signal.SIGSTOP)
                    samples["live, stuck"] += timed_writes(tee, args.writes, timer, args.writes)
                    sent += tee.stats.sent
                finally:
                    os.kill(viewer.pid, signal.SIGCONT)
                    tee.close_server()
                    viewer.terminate()
                    try:
                        out, _ = viewer.communicate(timeout=10)
                        if out.strip():
                            received.append(int(out.split()[-1]))
                    except subprocess.TimeoutExpired:
                        viewer.kill()
                        viewer.communicate()
    base = statistics.median(samples["bare"]) / 1e3
    n = len(samples["bare"])
    print(
        f"one write, {args.repeats} x {args.writes} calls per variant ({len(topics)} topics of a tick, "
        f"timer cost {timer} ns subtracted)"
    )
    print(f"  {'variant':18s} {'median us':>10s} {'p99 us':>8s} {'ratio':>6s} {'extra per tick us':>18s}")
    for name in names:
        med = statistics.median(samples[name]) / 1e3
        print(
            f"  {name:18s} {med:10.2f} {percentile(samples[name], 99) / 1e3:8.2f} {med / base:6.2f} "
            f"{(med - base) * MESSAGES_PER_TICK:18.1f}"
        )
    print(
        f"  viewer: {sum(received)} of {sent} messages handed to the server arrived "
        f"({n} per variant; the stuck viewer's backlog dropped the rest)"
    )


if __name__ == "__main__":
    main()

"""Session log: cost of one write, and read/decode throughput, beside the bare mcap library.

    python3 benchmarks/bench_log.py

Write: median time of one SessionLog.write of a /control/command payload (JSON encoding included),
beside the bare mcap Writer.add_message of the same message (a) with the same JSON encoding and
(b) with pre-encoded bytes, all in this run, timed per call with perf_counter_ns (the timer's own
cost, measured, is subtracted). Goal: median <= ~10 us.

Read: messages per second through read_session + Session.iter_messages (JSON decoded), beside the
bare mcap reader iterating the same file (make_reader().iter_messages(), records only, no payload
decoding). Goal: >= 200k msg/s.
"""

from __future__ import annotations

import statistics
import tempfile
import time
from pathlib import Path

import orjson
from _synthetic_session import write_synthetic_session
from mcap.reader import make_reader
from mcap.writer import Writer

from orchard_hil.log import SessionLog, pose_in_frame, read_session

N_WRITES = 100_000
READ_SECONDS = 120.0  # [s] of generated session for the read figures
REPEATS = 3


def _timer_cost() -> int:
    samples = []
    for _ in range(10_000):
        t0 = time.perf_counter_ns()
        samples.append(time.perf_counter_ns() - t0)
    return int(statistics.median(samples))


def _payload(k: int) -> dict:
    return {"v": 0.5 + 1e-6 * k, "w": 0.1 - 1e-6 * k, "v_raw": 0.52, "w_raw": 0.11, "counter": k % 16}


def bench_session_log(path: Path, timer: int) -> float:
    samples = [0] * N_WRITES
    with SessionLog(path) as log:
        for k in range(N_WRITES):
            p = _payload(k)
            t0 = time.perf_counter_ns()
            log.write("/control/command", k * 10_000_000, p)
            samples[k] = time.perf_counter_ns() - t0
    return (statistics.median(samples) - timer) * 1e-3


def bench_session_log_other(path: Path, timer: int) -> tuple[float, float]:
    """(write of a /pose built with pose_in_frame, write_raw of 18 link bytes) medians [us]."""
    pose, raw = [0] * N_WRITES, [0] * N_WRITES
    data = bytes(range(18))
    with SessionLog(path) as log:
        for k in range(N_WRITES):
            t_ns = k * 10_000_000
            t0 = time.perf_counter_ns()
            log.write("/pose", t_ns, pose_in_frame(t_ns, 1e-3 * k, 2.0, 0.1))
            t1 = time.perf_counter_ns()
            log.write_raw("/raw/chassis/rx", t_ns, data)
            t2 = time.perf_counter_ns()
            pose[k], raw[k] = t1 - t0, t2 - t1
    return (statistics.median(pose) - timer) * 1e-3, (statistics.median(raw) - timer) * 1e-3


def bench_bare(path: Path, timer: int, encode: bool) -> float:
    samples = [0] * N_WRITES
    pre = orjson.dumps(_payload(0))
    with open(path, "wb") as fh:
        w = Writer(fh)
        w.start()
        sid = w.register_schema("orchard_hil.ControlCommand", "jsonschema", b"{}")
        cid = w.register_channel("/control/command", "json", sid)
        for k in range(N_WRITES):
            p = _payload(k)
            t_ns = k * 10_000_000
            t0 = time.perf_counter_ns()
            w.add_message(cid, t_ns, orjson.dumps(p) if encode else pre, t_ns)
            samples[k] = time.perf_counter_ns() - t0
        w.finish()
    return (statistics.median(samples) - timer) * 1e-3


def bench_read(path: Path) -> tuple[float, float, int]:
    """(bare mcap reader [s], read_session + iter_messages decoded [s], messages)."""
    bare, ours = [], []
    n = 0
    for _ in range(REPEATS):
        t0 = time.perf_counter()
        with open(path, "rb") as fh:
            n_bare = sum(1 for _ in make_reader(fh).iter_messages())
        bare.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        s = read_session(path)
        n = sum(1 for _ in s.iter_messages())
        ours.append(time.perf_counter() - t0)
        assert n == n_bare == s.message_count, (n, n_bare, s.message_count)
    return statistics.median(bare), statistics.median(ours), n


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        timer = _timer_cost()
        ours_w = statistics.median(bench_session_log(d / "w.mcap", timer) for _ in range(REPEATS))
        bare_enc = statistics.median(bench_bare(d / "b.mcap", timer, True) for _ in range(REPEATS))
        bare_pre = statistics.median(bench_bare(d / "p.mcap", timer, False) for _ in range(REPEATS))
        others = [bench_session_log_other(d / "o.mcap", timer) for _ in range(REPEATS)]
        pose_w = statistics.median(o[0] for o in others)
        raw_w = statistics.median(o[1] for o in others)
        print(f"write, median of {N_WRITES} calls (x{REPEATS} runs, timer cost {timer} ns subtracted):")
        print(f"  SessionLog.write                    {ours_w:6.2f} us   (goal <= ~10 us)")
        print(f"  SessionLog.write /pose + pose_in_frame {pose_w:5.2f} us")
        print(f"  SessionLog.write_raw (18 bytes)     {raw_w:6.2f} us")
        print(f"  mcap Writer.add_message + orjson    {bare_enc:6.2f} us   ratio {ours_w / bare_enc:5.2f}")
        print(f"  mcap Writer.add_message, bytes only {bare_pre:6.2f} us   ratio {ours_w / bare_pre:5.2f}")
        path = d / "read.mcap"
        written = write_synthetic_session(path, READ_SECONDS)
        bare_s, ours_s, n = bench_read(path)
        print(
            f"read {n} messages ({written} written, {READ_SECONDS:g} s at 100 Hz, "
            f"{path.stat().st_size / 1e6:.1f} MB), median of {REPEATS}:"
        )
        print(
            f"  mcap make_reader().iter_messages (no decoding)  {n / bare_s / 1e3:7.0f} k msg/s  "
            f"{bare_s:6.3f} s"
        )
        print(
            f"  read_session + iter_messages (JSON decoded)     {n / ours_s / 1e3:7.0f} k msg/s  "
            f"{ours_s:6.3f} s"
            f"   time ratio {ours_s / bare_s:4.2f}   (goal >= 200 k msg/s)"
        )


if __name__ == "__main__":
    main()

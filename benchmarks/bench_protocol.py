"""Encode + decode time per frame: our serial codec, our CAN codec, and pymavlink's MAVLink 2.

    python3 benchmarks/bench_protocol.py [--frames N] [--rounds R] [--old DIR] [--clock wall|cpu] [--stages]

Each path is a full send and receive of one message, as a real link does it:

* ours, serial: ``codec.encode`` (the message's compiled encoder: saturate, quantise, pack, E2E
  CRC-8) -> ``encode_frame`` (CRC-16, COBS) -> ``FrameDecoder.feed`` (COBS decode, CRC-16 check,
  header checks) -> ``codec.decode`` (length, E2E CRC-8, unpack, range checks, the message) ->
  ``E2ETracker.check``.
* ours, CAN: the same without the serial framing (python-can carries id and payload).
* reference, CAN: the CAN path through cantools (``codec.reference_encode``/``reference_decode``),
  what ``codec.encode``/``decode`` ran before they were compiled from the DBC.
* pymavlink: ``scaled_imu_encode(...).pack()`` (MAVLink 2, X.25 CRC with crc_extra) ->
  ``parse_buffer`` (header, CRC check, unpack into a message object).

The messages compared: our Imu (yaw rate and two accelerations, 8-byte payload) against MAVLink's
SCALED_IMU (the closest common-dialect IMU message, 22-byte payload); and our DriveCommand for the
command direction. The paths run interleaved, round by round, so machine load hits them alike;
medians over rounds are printed with ratios against pymavlink, overall, per round and of the
fastest rounds (issue goal: ours <= 0.2x, judged on the worse of the last two), and the load
average the figures were taken under. ``--old DIR`` (a worktree of an older commit,
``git worktree add --detach DIR COMMIT``): that tree's serial and CAN paths too, in a worker process
importing its ``protocols`` (this script, run there with ``PYTHONPATH=DIR``), interleaved in the same
rounds, printed as "old ..." beside ours (then run in a worker of this tree, the same kind of
process), with new / old per round. ``--clock cpu``: each round
timed by the thread's CPU time (``time.thread_time``) instead of the wall clock, so that the time
the process waits for a core on a shared machine is not counted (the wall clock is the default).
``--stages``: where one serial Imu frame's time goes instead: the path built up a step at a time
(encode; + framing; + the frame decoder; + decode; + the E2E check), each timed by the thread's CPU
time, interleaved over the rounds; the median of each and its increment over the one before.
``--instructions``: the serial paths in machine instructions per frame instead (valgrind's
cachegrind, ``apt-get install valgrind``), this tree and ``--old``'s: each path run with ``--frames``
frames and with none, in processes of their own with a fixed hash seed, the difference over the
frames; a figure the load of a shared machine does not move, read beside the CPU-time ratios (an
instruction is not a nanosecond).
pymavlink is a benchmark-only dependency (``pip install -e '.[bench]'``).
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import common as mavlink2

from protocols import codec
from protocols.e2e import E2ETracker, E2EVerdict
from protocols.framing import FrameDecoder, encode_frame
from protocols.messages import DriveCommand, Imu

GOAL = 0.2  # issue 16: serial at most 0.2x pymavlink (it was 0.3)
CLOCKS = {"wall": time.perf_counter, "cpu": time.thread_time}
clock = time.perf_counter  # set by main (--clock)


def serial_path(message, frames: int) -> float:
    decoder, tracker = FrameDecoder(), E2ETracker()
    got = 0
    t0 = clock()
    for k in range(frames):
        wire = encode_frame(*codec.encode(message, k))
        for can_id, data in decoder.feed(wire):
            _, counter = codec.decode(can_id, data)
            tracker.check(can_id, counter)
            got += 1
    dt = clock() - t0
    assert got == frames and not decoder.rejected
    return dt / frames


def can_path(message, frames: int, encode=codec.encode, decode=codec.decode) -> float:
    tracker = E2ETracker()
    t0 = clock()
    for k in range(frames):
        can_id, data = encode(message, k)
        _, counter = decode(can_id, data)
        tracker.check(can_id, counter)
    dt = clock() - t0
    assert tracker.counts[E2EVerdict.OK] == frames - 1
    return dt / frames


def mavlink_path(frames: int) -> float:
    tx = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    rx = mavlink2.MAVLink(None, srcSystem=2, srcComponent=1)
    got = 0
    t0 = clock()
    for k in range(frames):
        buf = tx.scaled_imu_encode(k, 981, -20, 100, 5, -3, 10, 0, 0, 0).pack(tx)
        for msg in rx.parse_buffer(buf) or ():
            got += msg.get_msgId() == mavlink2.MAVLINK_MSG_ID_SCALED_IMU
    dt = clock() - t0
    assert got == frames and rx.total_receive_errors == 0
    return dt / frames


def stages(frames: int, rounds: int) -> None:
    """The serial Imu path built up a step at a time, CPU time per frame [us] (``--stages``)."""
    imu = Imu(yaw_rate=0.1, accel_x=0.81, accel_y=-0.2)
    enc, dec = codec.encode, codec.decode

    def upto(n: int) -> float:
        decoder, tracker = FrameDecoder(), E2ETracker()
        t0 = time.thread_time()
        for k in range(frames):
            message = enc(imu, k)
            if n < 2:
                continue
            wire = encode_frame(*message)
            if n < 3:
                continue
            for can_id, data in decoder.feed(wire):
                if n < 4:
                    continue
                _, counter = dec(can_id, data)
                if n < 5:
                    continue
                tracker.check(can_id, counter)
        return (time.thread_time() - t0) / frames

    names = ["codec.encode", "+ encode_frame", "+ FrameDecoder.feed", "+ codec.decode", "+ E2ETracker.check"]
    samples: list[list[float]] = [[] for _ in names]
    for _ in range(rounds):
        for i in range(len(names)):
            samples[i].append(upto(i + 1))
    print(f"serial Imu, built up a step at a time: CPU time per frame, median of {rounds} rounds x {frames}")
    before = 0.0
    for name, values in zip(names, samples):
        med = statistics.median(values)
        print(f"  {name:22s} {med * 1e6:6.2f} us  (this step {(med - before) * 1e6:+.2f} us)")
        before = med


def our_paths(frames: int) -> dict[str, Callable[[], float]]:
    imu, drive = Imu(yaw_rate=0.1, accel_x=0.81, accel_y=-0.2), DriveCommand(v=0.5, w=-0.25)
    return {
        "serial Imu": lambda: serial_path(imu, frames),
        "CAN Imu": lambda: can_path(imu, frames),
        "serial DriveCommand": lambda: serial_path(drive, frames),
        "CAN DriveCommand": lambda: can_path(drive, frames),
    }


def worker(frames: int) -> None:
    """Run the path named on each stdin line, print its time per frame [s] (``--old``'s tree)."""
    paths = our_paths(frames)
    print(Path(codec.__file__).resolve().parent.parent, flush=True)
    for line in sys.stdin:
        print(repr(paths[line.strip()]()), flush=True)


class OldTree:
    """This script as a worker process importing the ``protocols`` of ``root`` (an older tree's,
    or this one's)."""

    def __init__(self, root: Path, frames: int, clock_name: str) -> None:
        env = dict(os.environ, PYTHONPATH=str(root))
        self.proc = subprocess.Popen(
            [sys.executable, __file__, "--worker", "--frames", str(frames), "--clock", clock_name],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
            env=env,
            cwd=root,
        )
        assert self.proc.stdin is not None and self.proc.stdout is not None
        self._in, self._out = self.proc.stdin, self.proc.stdout
        where = Path(self._out.readline().strip())
        if where != root.resolve():
            self.close()
            raise SystemExit(f"error: the worker imported protocols from {where}, not {root}")

    def run(self, name: str) -> float:
        self._in.write(name + "\n")
        self._in.flush()
        return float(self._out.readline())

    def close(self) -> None:
        self._in.close()
        self.proc.wait(timeout=10)


def instructions_child(name: str, frames: int) -> None:
    """One serial path, ``frames`` frames after one to warm up (``--instructions``' process)."""
    message = {
        "Imu": Imu(yaw_rate=0.1, accel_x=0.81, accel_y=-0.2),
        "DriveCommand": DriveCommand(v=0.5, w=-0.25),
    }
    serial_path(message[name], 1)  # the codec built, the code paths warm: counted in both runs alike
    if frames:
        serial_path(message[name], frames)


def instructions(root: Path, name: str, frames: int) -> int:
    """cachegrind's instruction count of an ``instructions_child`` process of the tree ``root``."""
    cmd = ["valgrind", "--tool=cachegrind", "--cache-sim=no", "--cachegrind-out-file=/dev/null"]
    cmd += [sys.executable, __file__, "--ir-child", name, "--frames", str(frames)]
    env = dict(os.environ, PYTHONPATH=str(root), PYTHONHASHSEED="0")
    done = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=root, check=True)
    m = re.search(r"I\s+refs:\s+([\d,]+)", done.stderr)
    if m is None:
        raise SystemExit(f"error: no instruction count from valgrind for {root}:\n{done.stderr[-2000:]}")
    return int(m.group(1).replace(",", ""))


def count_instructions(frames: int, old: Path | None) -> None:
    """``--instructions``: instructions per frame of the serial paths, this tree and ``old``."""
    if shutil.which("valgrind") is None:
        raise SystemExit("error: --instructions needs valgrind (apt-get install valgrind)")
    trees = {"ours": Path(__file__).resolve().parent.parent} | ({"old": old} if old else {})
    print(f"serial paths in instructions per frame (cachegrind), {frames} frames less none")
    for name in ("Imu", "DriveCommand"):
        per = {
            k: (instructions(t, name, frames) - instructions(t, name, 0)) / frames for k, t in trees.items()
        }
        ratio = f"  ours / old {per['ours'] / per['old']:.3f}" if "old" in per else ""
        print(f"  serial {name:14s} " + "  ".join(f"{k} {v:8.0f}" for k, v in per.items()) + ratio)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--frames", type=int, default=1000, help="frames per path per round")
    parser.add_argument("--rounds", type=int, default=60, help="interleaved rounds; medians are printed")
    parser.add_argument("--old", type=Path, help="also an older tree's paths (a worktree), side by side")
    parser.add_argument("--clock", choices=sorted(CLOCKS), default="wall", help="time rounds by (see above)")
    parser.add_argument("--stages", action="store_true", help="where one serial Imu frame's time goes")
    parser.add_argument("--instructions", action="store_true", help="instructions per frame (valgrind)")
    parser.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--ir-child", help=argparse.SUPPRESS)
    args = parser.parse_args()
    global clock
    clock = CLOCKS[args.clock]
    if args.worker:
        worker(args.frames)
        return
    if args.ir_child:
        instructions_child(args.ir_child, args.frames)
        return
    if args.instructions:
        count_instructions(args.frames, args.old)
        return
    if args.stages:
        stages(args.frames, args.rounds)
        return
    imu = Imu(yaw_rate=0.1, accel_x=0.81, accel_y=-0.2)
    ours = our_paths(args.frames)
    paths: dict[str, Callable[[], float]] = {
        "pymavlink MAVLink 2 SCALED_IMU": lambda: mavlink_path(args.frames)
    }
    old = OldTree(args.old, args.frames, args.clock) if args.old else None
    # beside an old tree's worker, ours run in a worker of this tree too: the same kind of process
    # (this one also holds pymavlink and cantools: a larger heap than a worker's)
    new = OldTree(Path(__file__).resolve().parent.parent, args.frames, args.clock) if old else None
    for name, fn in ours.items():
        if old is not None and new is not None:
            paths[f"ours {name}"] = lambda name=name: new.run(name)  # type: ignore[misc]
            paths[f"old {name}"] = lambda name=name: old.run(name)  # type: ignore[misc]
        else:
            paths[f"ours {name}"] = fn
    paths["reference (cantools) CAN Imu"] = lambda: can_path(
        imu, args.frames, codec.reference_encode, codec.reference_decode
    )
    samples: dict[str, list[float]] = {name: [] for name in paths}
    for fn in paths.values():
        fn()  # warm-up
    for _ in range(args.rounds):
        for name, fn in paths.items():
            samples[name].append(fn())
    base_name = "pymavlink MAVLink 2 SCALED_IMU"
    baseline = statistics.median(samples[base_name])
    print(
        f"encode + decode per frame ({args.clock} clock), {args.rounds} interleaved rounds x {args.frames} "
        "frames; load average "
        + ", ".join(f"{v:.2f}" for v in os.getloadavg())
        + f" (1, 5, 15 min) on {os.cpu_count()} cores"
    )
    print(
        f"{'path':34s} {'median [us]':>12s} {'min [us]':>10s} {'ratio':>7s} {'ratio/round':>12s} "
        f"{'min ratio':>10s}"
    )
    ratios, min_ratios = {}, {}
    for name, values in samples.items():
        med = statistics.median(values)
        # the median over rounds of (this path / pymavlink in the same round): robust to load drifts
        ratios[name] = statistics.median(v / b for v, b in zip(values, samples[base_name]))
        # fastest round over fastest round: the least disturbed by the machine's stalls, which hit the
        # longer pymavlink rounds more often and so flatter the per-round ratio under load
        min_ratios[name] = min(values) / min(samples[base_name])
        print(
            f"{name:34s} {med * 1e6:12.2f} {min(values) * 1e6:10.2f} {med / baseline:7.3f} "
            f"{ratios[name]:12.3f}"
            f" {min_ratios[name]:10.3f}"
        )
    worst = max(max(ratios[n], min_ratios[n]) for n in samples if n.startswith("ours"))
    verdict = "met" if worst <= GOAL else "NOT met"
    print(f"goal ours <= {GOAL}x pymavlink: {verdict} (worst of the per-round and min ratios {worst:.3f})")
    speedup = statistics.median(
        r / o for r, o in zip(samples["reference (cantools) CAN Imu"], samples["ours CAN Imu"])
    )
    print(f"compiled codec vs cantools reference, CAN Imu: {speedup:.1f}x faster (median per round)")
    if old is not None and new is not None:
        old.close()
        new.close()
        print(f"ours / old ({args.old}), median per round:")
        for name in ours:
            r = statistics.median(n / o for n, o in zip(samples[f"ours {name}"], samples[f"old {name}"]))
            print(f"  {name:24s} {r:.3f}")


if __name__ == "__main__":
    main()

"""One control tick's compute time, broken down: EKF, controller, encode, log; goal < 150 us median.

    python3 benchmarks/bench_tick.py [--scenario ci_short.toml] [--seconds 20] [--repeats 5] [--top 25]

Inputs: a realistic 100 Hz closed loop, recorded once in process (the real Tick from
``orchard_hil.run.main.build_tick`` against the emulator's World, ``orchard_hil.twin``), then
replayed tick by tick into freshly built Ticks while timing. The Tick is deterministic, so each
replay reproduces the recorded commands bit for bit (checked).

Per tick, timed with perf_counter_ns:

- tick      ``Tick.step`` whole, uninstrumented (the figure against the goal);
- EKF       the estimator's update_chassis / update_odometry / update_gyro / update_gnss /
            update_gnss_epoch / estimate calls (a call inside another, counted once),
  GNSS      ``GnssInput.feed`` (NMEA parsing, pymap3d), both inside Tick.step;
- control   ``controller.step`` (Improved DPRL-TVITSMC, docs/CONTROL_LAW.md Eq. 10-26);
- reference ``trajectory.sample``;  supervisor ``Supervisor.step``;
- rest      the remainder of Tick.step (event ordering, limits, building the records);
- encode    codec.encode + framing.encode_frame of the frames the session sends (DriveCommand, and
            Control when there is one), as the serial link does in ``send``;
- log       what ``RunSession.run`` writes per tick into a real SessionLog (sensor topics,
            ``/tick/inputs`` with ``TickInputs.to_json``, the tick's records, /pose, /tf, /loop/timing,
            raw tx and rx bytes), on a temporary MCAP file.

The parts come from an instrumented replay (each timed call wrapped; a part includes a little of its
wrapper's own cost, measured and printed); ``tick`` from an uninstrumented replay interleaved with
it, so a machine stall hits both alike; ``rest`` is, tick by tick, the uninstrumented step minus the
timed parts of the same tick (so it is slightly low). Prints per-part medians and p99 [us] and shares, the
per-tick total
(tick + encode + log) median and p99, and -- as the live run does it, the session log written by
a BackgroundLog thread between ticks -- the loop thread's total (tick + encode + queueing) against
the 150 us goal.

Then one more replay under cProfile, Tick.step only: the functions by their own time (tottime) per
tick, and that time summed by where the code lives (filterpy, scipy, numpy, pynmeagps, each
orchard_hil package). The profiler's cost per call inflates the small functions, so its
microseconds are read as shares of its own total, which is printed beside the uninstrumented step.
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import statistics
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from orchard_hil.estimation import PoseEstimator, models
from orchard_hil.log import SessionLog
from orchard_hil.log.records import (
    ChassisStatusRecord,
    ImuRecord,
    LoopTimingRecord,
    OdometryRecord,
    write_record,
)
from orchard_hil.log.sink import LogSink
from orchard_hil.run.main import build_tick
from orchard_hil.run.rate import percentile
from orchard_hil.run.session import write_tick_inputs, write_tick_output
from orchard_hil.run.tick import Tick, TickInputs, TickOutput
from orchard_hil.twin import closed_loop, load
from protocols import codec, framing
from protocols.messages import Control, DriveCommand, Imu, WheelOdometry

REPO = Path(__file__).resolve().parent.parent

_PROCESS_NOISE = models.process_noise
GOAL_US = 150.0
T0_NS = 1_700_000_000_000_000_000  # [ns] log time of session time 0 (Unix epoch based, as live)
PARTS = ("EKF", "GNSS", "control", "reference", "supervisor")
NESTED = ("predict", "Q", "update")  # inside EKF: predict, models.process_noise, the filter's gated_update


class Buckets:
    """Nanoseconds spent per part in the current tick, and the number of timed calls."""

    def __init__(self) -> None:
        self.ns = dict.fromkeys(PARTS + NESTED, 0)
        self.n = dict.fromkeys(PARTS + NESTED, 0)
        self.depth = dict.fromkeys(PARTS + NESTED, 0)
        self.calls = 0

    def reset(self) -> None:
        for k in self.ns:
            self.ns[k] = 0
            self.n[k] = 0
        self.calls = 0

    def wrap(self, part: str, fn: Callable[..., Any]) -> Callable[..., Any]:
        """``fn`` timed into ``part``; a call made inside another timed call of the same part (the
        epoch's one-by-one fallback to update_gnss) is not counted a second time."""
        ns, count, depth = self.ns, self.n, self.depth
        clock = time.perf_counter_ns

        def timed(*args: Any) -> Any:
            if depth[part]:
                return fn(*args)
            depth[part] += 1
            t0 = clock()
            try:
                return fn(*args)
            finally:
                ns[part] += clock() - t0
                depth[part] -= 1
                count[part] += 1
                self.calls += 1

        return timed


def wrapper_cost_ns(n: int = 200_000) -> float:
    """What wrapping adds to one call [ns]: a wrapped no-op minus the bare no-op, median of 5."""

    def noop(*args: Any) -> None:
        return None

    b = Buckets()
    wrapped = b.wrap("EKF", noop)
    costs = []
    for _ in range(5):
        t0 = time.perf_counter_ns()
        for _ in range(n):
            noop(1.0)
        t1 = time.perf_counter_ns()
        for _ in range(n):
            wrapped(1.0)
        t2 = time.perf_counter_ns()
        costs.append(((t2 - t1) - (t1 - t0)) / n)
    return statistics.median(costs)


def instrument(tick: Tick, b: Buckets) -> None:
    """Wrap each stage's method on its instance (for this replay only) to time it in its bucket."""
    est = tick.estimator
    assert isinstance(est, PoseEstimator)  # the stages below are the EKF estimator's
    # process_noise is looked up on the module at each call: wrap it there, for this replay only
    models.process_noise = b.wrap("Q", _PROCESS_NOISE)
    ekf_methods = (
        "update_odometry",
        "update_gyro",
        "update_chassis",
        "update_gnss",
        "update_gnss_epoch",
        "estimate",
    )
    stages: list[tuple[object, str, str]] = [
        (est, "predict", "predict"),
        (est._ekf, "gated_update", "update"),
        *((est, name, "EKF") for name in ekf_methods),
        (tick.gnss_input, "feed", "GNSS"),
        (tick.controller, "step", "control"),
        (tick.trajectory, "sample", "reference"),
        (tick.supervisor, "step", "supervisor"),
    ]
    for owner, method, bucket in stages:
        setattr(owner, method, b.wrap(bucket, getattr(owner, method)))


def encode_frames(out: TickOutput, k: int) -> list[bytes]:
    """The serial wire bytes the session sends for one tick (Link.send: codec, then framing)."""
    wires = []
    if out.control is not None:
        can_id, data = codec.encode(Control(out.control), k & 0xF)
        wires.append(framing.encode_frame(can_id, data))
    can_id, data = codec.encode(DriveCommand(out.v, out.w), k & 0xF)
    wires.append(framing.encode_frame(can_id, data))
    return wires


def rx_wire(inputs: TickInputs, k: int) -> list[bytes]:
    """Serial bytes like those the chassis sent for this tick's telemetry (for the raw rx topic)."""
    wires = []
    for s in inputs.odometry:
        wires.append(framing.encode_frame(*codec.encode(WheelOdometry(s.v_left, s.v_right), k & 0xF)))
    for m in inputs.imu:
        wires.append(framing.encode_frame(*codec.encode(Imu(m.yaw_rate, m.accel_x, m.accel_y), k & 0xF)))
    return wires


def log_tick(log: LogSink, inputs: TickInputs, out: TickOutput, tx: list[bytes], rx: list[bytes]) -> None:
    """The writes ``RunSession.run`` makes for one tick (same topics, same calls, same payloads)."""
    ns = lambda t: T0_NS + int(round(t * 1e9))  # noqa: E731
    for s in inputs.odometry:
        write_record(log, ns(s.t), OdometryRecord(s.v_left, s.v_right, 0, "OK"))
    for i in inputs.imu:
        write_record(log, ns(i.t), ImuRecord(i.yaw_rate, i.accel_x, i.accel_y))
    for st in inputs.status:
        write_record(
            log,
            ns(st.t),
            ChassisStatusRecord("ENABLED", st.faults, st.battery_voltage, st.last_command_counter),
        )
    for c in inputs.gnss:
        log.write_raw("/raw/gnss/rx", ns(c.t), c.data)
    t_ns = ns(inputs.t)
    write_tick_inputs(log, inputs, t_ns)
    write_tick_output(log, out, t_ns, ns)
    for wire in rx:
        log.write_raw("/raw/chassis/rx", t_ns, wire)
    for wire in tx:
        log.write_raw("/raw/chassis/tx", t_ns, wire)
    write_record(log, t_ns, LoopTimingRecord(inputs.dt, 8e-5, 1e-5, 0, 0, 7e-5))


def replay_plain(host: Any, recorded: list[TickInputs]) -> tuple[list[float], list[tuple[float, float]]]:
    tick, _ = build_tick(host, REPO / "configs")
    samples: list[float] = []
    commands: list[tuple[float, float]] = []
    clock = time.perf_counter_ns
    for inputs in recorded:
        t0 = clock()
        out = tick.step(inputs)
        samples.append(clock() - t0)
        commands.append((out.v, out.w))
    return samples, commands


def replay_queued_log(
    host: Any, recorded: list[TickInputs], rx: list[list[bytes]], log_path: Path
) -> list[float]:
    """The loop thread's logging cost as the live run has it: records queued to a BackgroundLog,
    whose writer thread drains them after each tick (kick), between ticks."""
    from orchard_hil.log.background import BackgroundLog

    tick, _ = build_tick(host, REPO / "configs")
    clock = time.perf_counter_ns
    queued: list[float] = []
    with SessionLog(log_path) as log, BackgroundLog(log) as bg:
        for k, inputs in enumerate(recorded):
            out = tick.step(inputs)
            tx = encode_frames(out, k)
            t2 = clock()
            log_tick(bg, inputs, out, tx, rx[k])
            bg.kick()
            queued.append(clock() - t2)
            deadline = clock() + 2_000_000  # the loop's sleep: the writer drains meanwhile
            while bg.pending and clock() < deadline:
                time.sleep(0.0002)
    return queued


def replay_parts(
    host: Any, recorded: list[TickInputs], rx: list[list[bytes]], log_path: Path, wrap_ns: float
) -> dict[str, list[float]]:
    tick, _ = build_tick(host, REPO / "configs")
    b = Buckets()
    instrument(tick, b)
    clock = time.perf_counter_ns
    res: dict[str, list[float]] = {
        k: [] for k in (*PARTS, *NESTED, "encode", "log", "n_predict", "n_Q", "n_update")
    }
    with SessionLog(log_path) as log:
        for k, inputs in enumerate(recorded):
            b.reset()
            out = tick.step(inputs)
            t1 = clock()
            tx = encode_frames(out, k)
            t2 = clock()
            log_tick(log, inputs, out, tx, rx[k])
            t3 = clock()
            for p in PARTS + NESTED:
                res[p].append(b.ns[p])
            res["n_predict"].append(b.n["predict"])
            res["n_Q"].append(b.n["Q"])
            res["n_update"].append(b.n["update"])
            res["encode"].append(t2 - t1)
            res["log"].append(t3 - t2)
    models.process_noise = _PROCESS_NOISE
    res["writes"] = [sum(log.counts.values()) / len(recorded)]
    return res


def _owner(path: str, name: str) -> str:
    """Where a profiled function's code lives: the library, or the orchard_hil package (a C
    function by the module or type its name gives)."""
    for lib in ("filterpy", "scipy", "numpy", "pynmeagps", "pymap3d"):
        if f"/{lib}/" in path or (path == "~" and lib in name):
            return lib
    if "/orchard_hil/" in path:
        return "orchard_hil." + path.split("/orchard_hil/")[1].split("/")[0].removesuffix(".py")
    if "/protocols/" in path:
        return "protocols"
    return "Python (builtins, stdlib)"


def profile_step(host: Any, recorded: list[TickInputs]) -> tuple[pstats.Stats, float]:
    """One replay with Tick.step under cProfile: the stats, and the profiled time per tick [us]."""
    tick, _ = build_tick(host, REPO / "configs")
    prof = cProfile.Profile()
    t0 = time.perf_counter_ns()
    for inputs in recorded:
        prof.runcall(tick.step, inputs)
    return pstats.Stats(prof), (time.perf_counter_ns() - t0) / len(recorded) / 1e3


def print_profile(stats: pstats.Stats, per_tick_us: float, ticks: int, plain_us: float, top: int) -> None:
    rows = []  # (tottime [s], calls, label, owner)
    raw: dict[tuple[str, int, str], tuple[int, int, float, float, object]] = stats.stats  # type: ignore[attr-defined]
    for (path, line, name), (_, calls, tottime, _, _) in raw.items():
        label = f"{name} ({path.rsplit('/', 1)[-1]}:{line})" if line else name
        rows.append((tottime, calls, label, _owner(path, name)))
    total = sum(r[0] for r in rows)
    print(
        f"cProfile of Tick.step, {ticks} ticks: {per_tick_us:.0f} us per tick under the profiler "
        f"({plain_us:.0f} us median uninstrumented); own time (tottime) per tick, top {top}:"
    )
    print(f"  {'share':>6s} {'us/tick':>8s} {'calls/tick':>10s}  function")
    for tottime, calls, label, _ in sorted(rows, reverse=True)[:top]:
        print(f"  {tottime / total:6.1%} {tottime / ticks * 1e6:8.1f} {calls / ticks:10.2f}  {label}")
    by_owner: dict[str, float] = {}
    for tottime, _, _, owner in rows:
        by_owner[owner] = by_owner.get(owner, 0.0) + tottime
    print(
        "  own time by where the code lives: "
        + ", ".join(
            f"{owner} {t / total:.0%}" for owner, t in sorted(by_owner.items(), key=lambda kv: -kv[1])
        )
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenario", default="ci_short.toml", help="file under configs/")
    ap.add_argument("--seconds", type=float, default=20.0, help="[s] simulated closed loop to record")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--top", type=int, default=25, help="functions listed from the profile")
    args = ap.parse_args()
    host, emu = load(args.scenario)
    t0 = time.perf_counter()
    run = closed_loop(host, emu, duration=args.seconds)
    recorded = run.inputs
    states = {o.state.value for o in run.outputs}
    print(
        f"recorded {len(recorded)} ticks of {args.scenario} at {host.loop.rate_hz:g} Hz "
        f"({time.perf_counter() - t0:.1f} s; states {', '.join(sorted(states))}; "
        f"{sum(len(i.odometry) for i in recorded) / len(recorded):.1f} odometry, "
        f"{sum(len(i.imu) for i in recorded) / len(recorded):.1f} imu, "
        f"{sum(len(i.gnss) for i in recorded) / len(recorded):.2f} gnss chunks per tick)"
    )
    rx = [rx_wire(i, k) for k, i in enumerate(recorded)]
    wrap_ns = wrapper_cost_ns()
    plain: list[float] = []
    parts: dict[str, list[float]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.repeats):  # interleaved: a stall hits both replays alike
            samples, commands = replay_plain(host, recorded)
            if commands != run.commands:
                raise SystemExit(
                    "replay did not reproduce the recorded commands: the tick is not deterministic"
                )
            plain += samples
            got = replay_parts(host, recorded, rx, Path(tmp) / f"t{r}.mcap", wrap_ns)
            # the rest of Tick.step, tick by tick: the uninstrumented step minus the timed parts
            got["rest"] = [p - sum(got[x][k] for x in PARTS) for k, p in enumerate(samples)]
            for key, values in got.items():
                parts.setdefault(key, []).extend(values)
            parts.setdefault("log_queued", []).extend(
                replay_queued_log(host, recorded, rx, Path(tmp) / f"q{r}.mcap")
            )
    n = len(plain)
    tick_med = statistics.median(plain) / 1e3
    enc, lg = parts["encode"], parts["log"]
    totals = [p + e + g for p, e, g in zip(plain, enc, lg)]
    total_med, total_p99 = statistics.median(totals) / 1e3, percentile(totals, 99) / 1e3
    print(
        f"per tick, {args.repeats} replays x {len(recorded)} ticks = {n} samples "
        f"(wrapper cost {wrap_ns:.0f} ns per timed call)"
    )
    print(f"  {'part':28s} {'median us':>10s} {'p99 us':>8s} {'share of the sum of medians':>28s}")
    med_total = sum(statistics.median(parts[k]) for k in (*PARTS, "rest", "encode", "log"))
    labels = {
        "EKF": "EKF (updates + estimate)",
        "GNSS": "GNSS parse (NMEA, ENU)",
        "control": "controller step",
        "reference": "reference sample",
        "supervisor": "supervisor",
        "rest": "rest of Tick.step",
        "encode": "encode (codec + framing)",
        "log": "log (SessionLog writes)",
    }
    for key in (*PARTS, "rest", "encode", "log"):
        v = parts[key]
        print(
            f"  {labels[key]:28s} {statistics.median(v) / 1e3:10.1f} {percentile(v, 99) / 1e3:8.1f} "
            f"{statistics.median(v) / med_total:28.1%}"
        )
    print(
        f"  {'':28s} EKF: {statistics.fmean(parts['n_predict']):.2f} predicts per tick "
        f"({statistics.median(parts['predict']) / 1e3:.1f} us median tick), process noise Q rebuilt "
        f"{statistics.fmean(parts['n_Q']):.2f} times per tick ({statistics.median(parts['Q']) / 1e3:.1f} "
        "us), "
        f"{statistics.fmean(parts['n_update']):.2f} gated updates per tick "
        f"({statistics.median(parts['update']) / 1e3:.1f} us)"
    )
    with_gnss = [k for k, g in enumerate(parts["GNSS"]) if g > 0]
    if with_gnss:
        print(
            f"  {'':28s} ticks with GNSS bytes ({len(with_gnss)}): GNSS parse "
            f"{statistics.median(parts['GNSS'][k] for k in with_gnss) / 1e3:.1f} us, "
            f"EKF {statistics.median(parts['EKF'][k] for k in with_gnss) / 1e3:.1f} us, "
            f"Tick.step {statistics.median(plain[k] for k in with_gnss) / 1e3:.1f} us (medians)"
        )
    writes = statistics.fmean(parts["writes"])
    print(
        f"  {'':28s} log: {writes:.1f} writes per tick, {statistics.median(lg) / writes / 1e3:.1f} us per "
        "write (median tick)"
    )
    print(f"  {'Tick.step (uninstrumented)':28s} {tick_med:10.1f} {percentile(plain, 99) / 1e3:8.1f}")
    print(
        f"  {'total: step + encode + log':28s} {total_med:10.1f} {total_p99:8.1f}   (log written in the "
        "loop thread)"
    )
    lq = parts["log_queued"]
    live = [p + e + q for p, e, q in zip(plain, enc, lq)]
    live_med, live_p99 = statistics.median(live) / 1e3, percentile(live, 99) / 1e3
    print(
        f"  {'log queued (BackgroundLog)':28s} {statistics.median(lq) / 1e3:10.1f} "
        f"{percentile(lq, 99) / 1e3:8.1f}"
        f"   (the writer thread does the {statistics.median(lg) / 1e3:.0f} us of writing between ticks)"
    )
    print(
        f"  {'total in the loop thread':28s} {live_med:10.1f} {live_p99:8.1f}   as `orchard-hil run` does "
        "it; "
        f"goal < {GOAL_US:.0f} us median: ratio {live_med / GOAL_US:.2f} "
        f"({'met' if live_med < GOAL_US else 'MISSED'})"
    )
    stats, per_tick = profile_step(host, recorded)
    print_profile(stats, per_tick, len(recorded), tick_med, args.top)


if __name__ == "__main__":
    main()

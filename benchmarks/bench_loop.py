"""The fixed-rate loop's timing beside a naive ``time.sleep(period)`` loop, in the same run.

    python3 benchmarks/bench_loop.py [--rate 100] [--seconds 10] [--blocks 5] [--work-us 200] [--realtime 0]

Both loops run on the wall clock (time.monotonic / time.sleep) for ``--seconds`` each, in
``--blocks`` alternating blocks, so the machine's stalls (10-140 ms, several a second here) and
other load hit both alike. Each tick does ``--work-us`` of busy work, about the tick's measured
compute time (``benchmarks/bench_tick.py``).

fixed-rate  ``orchard_hil.run.rate.FixedRateSchedule`` as the live loop builds it (absolute deadlines
            t0 + k * period, sleep then spin for the last ``[loop] spin`` seconds, a tick a whole
            period late is skipped, never bursted);
naive       ``while True: work(); time.sleep(period)``.

Figures, per loop (all ticks of all blocks):

- mean period error   mean(dt - period) over executed ticks [ms]: the drift per tick; for the
                      fixed-rate loop a skip makes dt a whole period longer, so the line below
                      gives it with the skipped periods taken out (mean(dt - period * (1 + skipped)));
- wake error p50/p99  woke - (t0 + k * period) for the deadline k the tick stands for [us]. For the
                      naive loop k counts its own ticks, so the error is its accumulated drift;
- |dt - period| p99   the tick-to-tick jitter [ms];
- ticks short         ideal tick count (block length / period) minus ticks run: the fixed-rate
                      loop runs deadlines 0 .. n-1 and is short by its counted skips; the naive
                      loop runs until the block's wall time is up and is short by its drift;
- CPU                 process CPU time / wall time (time.process_time), the busy work included.

and the ratios fixed-rate / naive. ``--realtime P`` asks for SCHED_FIFO priority P first
(``request_realtime``, as ``orchard-hil run`` does); the line printed says whether it was granted.
"""

from __future__ import annotations

import argparse
import statistics
import time
from dataclasses import dataclass, field

from orchard_hil.run.config import LoopConfig
from orchard_hil.run.rate import FixedRateSchedule, percentile, request_realtime


@dataclass
class Figures:
    """Samples of one loop, summed over its blocks."""

    period_errors: list[float] = field(default_factory=list)  # [s] dt - period
    deadline_errors: list[float] = field(default_factory=list)  # [s] dt - period * (1 + deadlines skipped)
    wake_errors: list[float] = field(default_factory=list)  # [s] woke - ideal deadline
    ticks: int = 0
    ideal: int = 0
    skipped: int = 0
    cpu: float = 0.0  # [s]
    wall: float = 0.0  # [s]

    def summary(self, period: float) -> dict[str, float]:
        jitter = [abs(e) for e in self.period_errors]
        return {
            "mean period error [ms]": statistics.fmean(self.period_errors) * 1e3,
            "  the same, skips aside [ms]": statistics.fmean(self.deadline_errors) * 1e3,
            "wake error p50 [us]": percentile(self.wake_errors, 50) * 1e6,
            "wake error p99 [us]": percentile(self.wake_errors, 99) * 1e6,
            "|dt - period| p99 [ms]": percentile(jitter, 99) * 1e3,
            "ticks short of ideal": float(self.ideal - self.ticks),
            "skipped (counted)": float(self.skipped),
            "CPU [% of a core]": 100.0 * self.cpu / self.wall,
        }


def busy(seconds: float) -> None:
    end = time.perf_counter() + seconds
    while time.perf_counter() < end:
        pass


def fixed_rate_block(period: float, seconds: float, work: float, spin: float, fig: Figures) -> None:
    sched = FixedRateSchedule(period, time.monotonic, time.sleep, spin=spin)
    n = int(round(seconds / period))  # deadlines 0 .. n-1
    c0, w0 = time.process_time(), time.monotonic()
    while True:
        timing = sched.wait()
        if timing.index >= n:
            break
        fig.ticks += 1
        fig.skipped += timing.skipped
        fig.wake_errors.append(timing.wake_error)
        if timing.index > 0:
            fig.period_errors.append(timing.dt - period)
            fig.deadline_errors.append(timing.dt - period * (1 + timing.skipped))
        busy(work)
    fig.cpu += time.process_time() - c0
    fig.wall += time.monotonic() - w0
    fig.ideal += n


def naive_block(period: float, seconds: float, work: float, fig: Figures) -> None:
    c0, w0 = time.process_time(), time.monotonic()
    t0 = time.monotonic()
    last = None
    k = 0
    while True:
        woke = time.monotonic()
        if woke - t0 >= seconds:
            break
        fig.ticks += 1
        fig.wake_errors.append(woke - (t0 + k * period))
        if last is not None:
            fig.period_errors.append(woke - last - period)
            fig.deadline_errors.append(woke - last - period)
        last = woke
        k += 1
        busy(work)
        time.sleep(period)
    fig.cpu += time.process_time() - c0
    fig.wall += time.monotonic() - w0
    fig.ideal += int(round(seconds / period))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rate", type=float, default=100.0, help="[Hz]")
    ap.add_argument("--seconds", type=float, default=10.0, help="[s] of wall time per loop")
    ap.add_argument("--blocks", type=int, default=5, help="alternating blocks the time is split into")
    ap.add_argument("--work-us", type=float, default=200.0, help="[us] busy work per tick")
    ap.add_argument("--realtime", type=int, default=0, help="SCHED_FIFO priority to ask for (0: none)")
    args = ap.parse_args()
    period = 1.0 / args.rate
    spin = LoopConfig().spin
    scheduler = request_realtime(args.realtime)[1] if args.realtime > 0 else "SCHED_OTHER (not requested)"
    block = args.seconds / args.blocks
    fixed, naive = Figures(), Figures()
    for _ in range(args.blocks):
        fixed_rate_block(period, block, args.work_us * 1e-6, spin, fixed)
        naive_block(period, block, args.work_us * 1e-6, naive)
    a, b = fixed.summary(period), naive.summary(period)
    print(
        f"{args.rate:g} Hz, {args.seconds:g} s per loop in {args.blocks} alternating blocks, "
        f"{args.work_us:g} us work per tick, spin {spin * 1e3:g} ms; {scheduler}"
    )
    print(f"  {'':28s} {'fixed-rate':>11s} {'naive sleep':>12s} {'ratio':>7s}")
    for key in a:
        ratio = a[key] / b[key] if b[key] else float("nan")
        print(f"  {key:28s} {a[key]:11.4f} {b[key]:12.4f} {ratio:7.3f}")
    print(
        f"  {'ticks run / ideal':28s} {fixed.ticks:>5d}/{fixed.ideal:<5d} {naive.ticks:>6d}/{naive.ideal:<5d}"
    )


if __name__ == "__main__":
    main()

"""Where a GNSS epoch's tick spends its time, in process, part by part.

    python3 benchmarks/bench_gnss_tick.py [--scenario ci_short.toml] [--seconds 20] [--repeats 5]

Inputs: a 100 Hz closed loop recorded in process (``orchard_hil.twin.closed_loop``, the real Tick
against the emulator's World): its GNSS chunks (the emulator's epochs: RMC, GGA, GST, HDT) and the
ticks that carry them. Per part, the median over the epochs of the best of ``--repeats`` rounds
[us] (perf_counter_ns):

- queue       ``GnssPort.poll`` of one epoch written to a real pty (the reader thread's chunk);
- pynmeagps   per sentence type: ``NMEAReader.parse`` (how the decoder called it before), and
              the decoder's call now (pynmeagps' get_parts and checksum, then its payload
              definition converted field by field without the message object, the time and date
              fields left empty: ``orchard_hil.estimation.gnss_input.decode``);
- decoder     ``GnssInput.feed`` of the whole epoch (pynmeagps plus the raw-field checks and the
              epoch assembly);
- geodetic    ``LocalFrame.to_enu`` of the fix (pymap3d), inside the EKF update;
- EKF         ``PoseEstimator.update_gnss_epoch`` (the stacked filterpy update);
- log         ``write_tick_output``'s LocationFix of the fix, queued on a BackgroundLog;
- Tick.step   the whole step of the ticks with GNSS bytes, beside the median step of the others.
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path

from pynmeagps import VALCKSUM, NMEAReader
from pynmeagps.nmeahelpers import calc_checksum, get_parts

from orchard_hil.estimation import PoseEstimator
from orchard_hil.estimation.gnss_input import _NOT_DECODED, GnssInput, Sentence, decode
from orchard_hil.estimation.observations import GnssFix, GnssObservation
from orchard_hil.log import SessionLog
from orchard_hil.log.background import BackgroundLog
from orchard_hil.log.records import FIX, write_values
from orchard_hil.run.gnss_port import GnssPort, GnssPortConfig
from orchard_hil.run.main import build_tick
from orchard_hil.run.tick import TickInputs
from orchard_hil.twin import closed_loop, load

REPO = Path(__file__).resolve().parent.parent


def best_median(fn: Callable[[int], None], n: int, repeats: int) -> float:
    """Median over k < n of the best of ``repeats`` timings of ``fn(k)`` [us]."""
    best = [float("inf")] * n
    clock = time.perf_counter_ns
    for _ in range(repeats):
        for k in range(n):
            t0 = clock()
            fn(k)
            best[k] = min(best[k], (clock() - t0) / 1e3)
    return statistics.median(best)


def decoder_call(line: bytes) -> Sentence:
    """What ``GnssInput.feed`` does with a used sentence: pynmeagps' split and checksum, then its
    payload definition converted field by field (``gnss_input.decode``), the fields it leaves empty
    left out."""
    content, talker, kind, payload, checksum = get_parts(line)
    assert checksum.upper() == calc_checksum(content)
    fields: list[str | None] = payload
    for i in _NOT_DECODED.get(kind, ()):
        if i < len(payload):
            fields[i] = None
    return decode(talker, kind, fields)


def queue_us(epochs: list[bytes], repeats: int) -> float:
    master, slave = os.openpty()
    port = GnssPort(GnssPortConfig(port=os.ttyname(slave), exclusive=False))
    try:
        samples = []
        for _ in range(repeats):
            for data in epochs[:50]:
                os.write(master, data)
                while not port.wait(1.0):
                    pass
                time.sleep(0.002)  # the rest of the epoch's bytes
                t0 = time.perf_counter_ns()
                port.poll()
                samples.append((time.perf_counter_ns() - t0) / 1e3)
        return statistics.median(samples)
    finally:
        port.close()
        os.close(master)
        os.close(slave)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenario", default="ci_short.toml", help="file under configs/")
    ap.add_argument("--seconds", type=float, default=20.0, help="[s] simulated closed loop to record")
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    host, emu = load(args.scenario)
    recorded: list[TickInputs] = closed_loop(host, emu, duration=args.seconds).inputs
    gnss_ticks = [k for k, i in enumerate(recorded) if i.gnss]
    epochs = [c.data for i in recorded for c in i.gnss]
    print(
        f"{len(recorded)} ticks recorded, {len(gnss_ticks)} with GNSS bytes, "
        f"{statistics.median(map(len, epochs)):.0f} bytes per epoch (median)"
    )
    rows: list[tuple[str, float, str]] = [("queue (GnssPort.poll)", queue_us(epochs, args.repeats), "")]
    by_type: dict[str, list[bytes]] = {}
    for data in epochs:
        for line in data.splitlines(keepends=True):
            by_type.setdefault(line[3:6].decode(), []).append(line)
    old_sum = new_sum = 0.0
    for kind, lines in by_type.items():

        def library(k: int, ls: list[bytes] = lines) -> None:
            NMEAReader.parse(ls[k], validate=VALCKSUM)

        def ours(k: int, ls: list[bytes] = lines) -> None:
            decoder_call(ls[k])

        old = best_median(library, len(lines), args.repeats)
        new = best_median(ours, len(lines), args.repeats)
        old_sum, new_sum = old_sum + old, new_sum + new
        rows.append((f"pynmeagps {kind}", new, f"NMEAReader.parse {old:.1f} us"))
    rows.append(("pynmeagps, the epoch", new_sum, f"NMEAReader.parse {old_sum:.1f} us"))

    decoder_best = [float("inf")] * len(epochs)
    for _ in range(args.repeats):
        decoder = GnssInput(host.estimator.gnss)  # one per round, fed the epochs in order
        for k, data in enumerate(epochs):
            t0 = time.perf_counter_ns()
            decoder.feed(data, 0.1 * k)
            decoder_best[k] = min(decoder_best[k], (time.perf_counter_ns() - t0) / 1e3)
    rows.append(("decoder (GnssInput.feed)", statistics.median(decoder_best), "the epoch, whole"))

    # the EKF and the geodetic conversion, on the real estimator's state at each GNSS tick
    tick, _ = build_tick(host, REPO / "configs")
    est = tick.estimator
    assert isinstance(est, PoseEstimator)
    frame_times: list[float] = []
    ekf_times: list[float] = []
    step_gnss: list[float] = []
    step_other: list[float] = []
    fixes: list[GnssFix] = []
    clock = time.perf_counter_ns
    update = est.update_gnss_epoch

    def timed_update(t: float, observations: Sequence[GnssObservation]) -> list[bool]:
        frame = est.frame
        if frame is not None:
            for o in observations:
                if isinstance(o, GnssFix):
                    t0 = clock()
                    frame.to_enu(o.lat, o.lon, o.alt)
                    frame_times.append((clock() - t0) / 1e3)
        t0 = clock()
        out = update(t, observations)
        ekf_times.append((clock() - t0) / 1e3)
        return out

    est.update_gnss_epoch = timed_update  # type: ignore[method-assign]
    for inputs in recorded:
        t0 = clock()
        out = tick.step(inputs)
        (step_gnss if inputs.gnss else step_other).append((clock() - t0) / 1e3)
        fixes += out.fixes
    rows.append(("geodetic (LocalFrame.to_enu)", statistics.median(frame_times), "inside the EKF update"))
    rows.append(("EKF (update_gnss_epoch)", statistics.median(ekf_times), "filterpy, stacked rows"))
    with (
        tempfile.TemporaryDirectory() as tmp,
        SessionLog(Path(tmp) / "b.mcap") as log,
        BackgroundLog(log) as bg,
    ):

        def log_fix(k: int) -> None:
            f = fixes[k]
            write_values(bg, FIX, k, (k, f.lat, f.lon, f.alt, f.sigma_east, f.sigma_north))

        rows.append(("log (LocationFix, queued)", best_median(log_fix, len(fixes), args.repeats), ""))
    rows.append(
        (
            "Tick.step, ticks with GNSS",
            statistics.median(step_gnss),
            f"the other ticks {statistics.median(step_other):.1f} us",
        )
    )
    for name, us, note in rows:
        print(f"  {name:30s} {us:8.1f} us   {note}")


if __name__ == "__main__":
    main()

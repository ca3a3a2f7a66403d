"""Identification on emulator sessions with known parameters: true against identified.

    PYTHONPATH=$PWD python3 benchmarks/identify_study.py [--seed N] [--keep DIR]

Records the drive of configs/identify_drive.toml with the closed-loop runner (the real host tick and
session log against the emulator's World on a simulated clock) on chassis that differ from a base
(the emulator's defaults: 80 ms lag, no latency, chi = 1, no ICR offset) in one parameter at a time,
runs the same identification as `orchard-hil identify` on each log, and prints a table: the true
value, the identified value with its 95 % interval, whether it is within 10 % of the truth (latency:
within 5 ms) and whether the interval covers the truth. Every row is printed, misses included.
For every latency session it also prints the command round trip from the chassis' command age
logged in /chassis/status (docs/CONTROL_LAW.md Eq. D19) beside the fitted latency: on this
simulated clock both are the two-way delay (command_latency + telemetry_latency).
``--only WORD`` runs only the cases whose label holds WORD (e.g. ``--only latency``: a short run).
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
import time
from pathlib import Path

from orchard_hil.identify.fit import Estimate, Identification
from orchard_hil.identify.pipeline import identify
from orchard_hil.identify.record import record_drive
from orchard_hil.identify.session import read_session_data
from orchard_hil.log import read_session

#: (label, [emulator.chassis] keys changed from the base, estimate checked, true value, tolerance)
#: tolerance: relative (10 %) or, for the latency, absolute 5 ms
CASES: list[tuple[str, dict[str, float], str, float]] = [
    ("lag 40 ms", {"motor_time_constant": 0.04}, "motor_time_constant", 0.04),
    ("lag 80 ms (base)", {}, "motor_time_constant", 0.08),
    ("lag 150 ms", {"motor_time_constant": 0.15}, "motor_time_constant", 0.15),
    ("latency 0 ms (base)", {}, "latency", 0.0),
    ("latency 20 ms", {"command_latency": 0.02}, "latency", 0.02),
    ("latency 50 ms", {"command_latency": 0.05}, "latency", 0.05),
    ("track factor 1.0 (base)", {}, "track_width_factor", 1.0),
    ("track factor 1.3", {"track_width_factor": 1.3}, "track_width_factor", 1.3),
    ("ICR offset 0 m (base)", {}, "icr_offset", 0.0),
    ("ICR offset 0.1 m", {"icr_offset": 0.1}, "icr_offset", 0.1),
    # ci_short with a slow outer loop on the heavy preset (a weaker left side, 1.4 m/s wheel limit the
    # outer wheel of the headland turn reaches): a tracked session, not the identify drive
    ("heavy slow-loop: left lag", {"_heavy_slow": 1.0}, "left.time_constant", 0.12),
    ("heavy slow-loop: right lag", {"_heavy_slow": 1.0}, "right.time_constant", 0.12),
    ("heavy slow-loop: left gain", {"_heavy_slow": 1.0}, "left.gain", 0.97),
    ("heavy slow-loop: latency", {"_heavy_slow": 1.0}, "latency", 0.04),
    ("heavy slow-loop: wheel limit", {"_heavy_slow": 1.0}, "max_wheel_speed", 1.4),
]
REPO = Path(__file__).resolve().parents[1]


def heavy_slow_session(path: Path, seed: int | None) -> Path:
    """ci_short with k = 0.6, 0.6, 3 on configs/chassis_heavy.toml, 26 s, on the simulated clock."""
    import tomlkit

    doc = tomlkit.parse((REPO / "configs" / "ci_short.toml").read_text())
    doc["controller"]["channels"]["k"] = [0.6, 0.6, 3.0]
    scenario = path.with_suffix(".toml")
    scenario.write_text(tomlkit.dumps(doc))
    return record_drive(
        path,
        scenario=scenario,
        chassis_file=REPO / "configs" / "chassis_heavy.toml",
        seed=seed,
        duration=26.0,
    )


#: [s] the latency's tolerance; every other parameter: 10 % of the truth
LATENCY_TOLERANCE = 0.005
#: for a true value of 0 a relative tolerance is empty: this absolute one is used instead
ZERO_TOLERANCE = {"icr_offset": 0.01}


def within(name: str, truth: float, value: float) -> bool:
    if name == "latency":
        return abs(value - truth) <= LATENCY_TOLERANCE
    if truth == 0.0:
        return abs(value) <= ZERO_TOLERANCE[name]
    return abs(value - truth) <= 0.1 * abs(truth)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=None, help="emulator seed (default: the scenario's)")
    parser.add_argument("--keep", type=Path, default=None, help="keep the session logs in this directory")
    parser.add_argument("--only", default=None, help="only the cases whose label holds this word")
    args = parser.parse_args()
    directory = args.keep or Path(tempfile.mkdtemp(prefix="identify-study-"))
    directory.mkdir(parents=True, exist_ok=True)
    sessions: dict[str, Identification] = {}
    by_label: dict[str, Identification] = {}
    rows = []
    misses = 0
    for label, keys, name, truth in CASES:
        if args.only is not None and args.only not in label:
            continue
        key = repr(sorted(keys.items()))
        if key not in sessions:
            t0 = time.perf_counter()
            target = directory / f"session{len(sessions)}.mcap"
            log = (
                heavy_slow_session(target, args.seed)
                if "_heavy_slow" in keys
                else record_drive(target, chassis=keys, seed=args.seed)
            )
            t1 = time.perf_counter()
            sessions[key] = identify(read_session_data(read_session(log)))
            print(
                f"recorded {keys or 'base'}: {t1 - t0:.1f} s, identified in {time.perf_counter() - t1:.1f} s",
                file=sys.stderr,
            )
        result = sessions[key]
        by_label[label] = result
        try:
            e = result.estimate(name)
        except KeyError:  # a wheel limit the drive never asked for is not estimated at all
            e = Estimate(name, math.nan, math.inf, "", False, "not estimated: the drive stayed within it")
        ok = e.identifiable and within(name, truth, e.value)
        covers = e.identifiable and e.covers(truth)
        misses += not (ok and covers)
        rows.append((label, name, truth, e, ok, covers))
    print(
        f"{'session':24s} {'parameter':20s} {'true':>8s} {'identified':>11s} "
        f"{'95 % interval':>24s}  within  covers"
    )
    for label, name, truth, e, ok, covers in rows:
        if not e.identifiable:
            print(f"{label:24s} {name:20s} {truth:8.4g} {'unidentifiable':>36s}  ({e.why})")
            continue
        interval = f"[{e.low:.4g}, {e.high:.4g}]"
        print(
            f"{label:24s} {name:20s} {truth:8.4g} {e.value:11.4g} {interval:>24s}  "
            f"{'yes' if ok else 'NO':6s}  {'yes' if covers else 'NO'}"
        )
    age_rows = 0
    for label, name, truth, _, _, _ in rows:
        if name != "latency":
            continue
        trip = by_label[label].age_round_trip
        if trip is None:
            print(f"{label:24s} {'round trip (D19)':20s} {truth:8.4g} {'not available':>36s}")
            continue
        ok = abs(trip.median - truth) <= LATENCY_TOLERANCE
        covers = trip.low - 0.0005 <= truth <= trip.high + 0.0005  # the age's 1 ms rounding
        misses += not (ok and covers)
        age_rows += 1
        interval = f"[{trip.low:.4g}, {trip.high:.4g}]"
        print(
            f"{label:24s} {'round trip (D19)':20s} {truth:8.4g} {trip.median:11.4g} {interval:>24s}  "
            f"{'yes' if ok else 'NO':6s}  {'yes' if covers else 'NO'}  ({trip.samples} echoes, "
            f"{trip.dropped} dropped; the fitted latency "
            f"{1e3 * (by_label[label].estimate('latency').value - trip.median):+.1f} ms from it)"
        )
    total = len(rows) + age_rows
    print(f"{total - misses} of {total} rows within tolerance with the interval covering the truth")
    print(f"(tolerance: 10 % of the truth, latency {LATENCY_TOLERANCE * 1e3:.0f} ms, a zero ICR offset 1 cm)")
    if args.keep is None:
        for p in [*directory.glob("*.mcap"), *directory.glob("*.toml")]:
            p.unlink()
        directory.rmdir()
    return 0 if misses == 0 else 1


if __name__ == "__main__":
    sys.exit(main())

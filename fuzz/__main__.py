"""Mutation fuzzing of every decoder and parser of the host's inputs, with oracles for each.

    python3 -m fuzz [--inputs 1000000] [--seed 1] [--only nmea,config,...]
    python3 -m fuzz --only nmea --seed 1 --replay 4711    # one input again, traceback shown
    python3 -m fuzz --only config --start 500000 --inputs 500000   # the second half of a 10^6 run
    python3 -m fuzz --only mcap --file fuzz-failures/mcap-....mcap

Decoders (``--only`` names):

``serial``, ``can``  the serial FrameDecoder and the CAN codec: :mod:`fuzz.protocol`'s own
            mutators and oracles, run in blocks of ``PROTOCOL_BLOCK`` inputs;
``nmea``    :class:`GnssInput` on windows of the real receivers' logs (``--nmea-dir``), lines mutated
            field-wise with the checksum recomputed or not, fed whole and line by line; what it yields
            goes through :meth:`PoseEstimator.update_gnss`;
``config``  ``load_host_config`` and ``load_emulator_config`` on mutated shipped configs (text-level,
            and value-level written back as TOML); a config that loads must survive its own log
            round trip (JSON of ``to_dict``, loaded again, equal) and its derived values;
``trajectory``  ``from_waypoint_file`` on mutated CSV files (parameters in the first comment line);
            an accepted trajectory must give finite samples over its finite duration;
``mcap``    ``read_session`` and ``Session.iter_messages`` on mutated real session logs (written here
            with :class:`SessionLog`), including damage behind a zeroed chunk CRC.

Every input either decodes or is rejected with the package's user-facing error (ConfigError,
OrchardHilError subclasses) or is counted and dropped (byte streams). Anything else escaping is an
*uncaught exception*; a result that breaks an oracle (a non-finite estimate, an NMEA sentence or
frame accepted with a wrong checksum, an unstable round trip) is a *violation*. For the first of
each kind the input is shrunk and written to ``--out`` with its traceback; the seed and index are
printed. Input ``i`` of decoder ``d`` is drawn from ``numpy.random.default_rng([seed, d, i])``, so
``--replay i`` regenerates it exactly. Exit code 1 when anything failed.
"""

from __future__ import annotations

import argparse
import logging
import math
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

from fuzz import ORDER
from fuzz.config import ConfigTarget
from fuzz.core import FuzzResult, Target, outcome, report, run_target
from fuzz.mcap import McapTarget
from fuzz.nmea import NmeaTarget
from fuzz.protocol import run_protocol
from fuzz.trajectory import TrajectoryTarget

TARGETS: dict[str, type[Target]] = {
    "nmea": NmeaTarget,
    "config": ConfigTarget,
    "trajectory": TrajectoryTarget,
    "mcap": McapTarget,
}


def make_target(name: str, workdir: Path) -> Target:
    cls: type = TARGETS[name]
    target: Target = cls(workdir)
    return target


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python3 -m fuzz", description=__doc__.split("\n")[0])
    parser.add_argument("--inputs", type=int, default=1_000_000, help="inputs per decoder")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument(
        "--start",
        type=int,
        default=0,
        help="number of the first input (a run split as --start 0 --inputs N and --start N --inputs N "
        "in two processes tries the same inputs as one --inputs 2N run)",
    )
    parser.add_argument(
        "--only", default=",".join(ORDER), help=f"comma-separated decoders ({', '.join(ORDER)})"
    )
    parser.add_argument(
        "--budget",
        type=float,
        default=math.inf,
        help="stop a decoder after this many seconds [s] (the inputs tried are reported)",
    )
    parser.add_argument(
        "--out", type=Path, default=Path("fuzz-failures"), help="where reproducers are written"
    )
    parser.add_argument(
        "--replay", type=int, help="run input number REPLAY of the one --only decoder, verbosely"
    )
    parser.add_argument("--file", type=Path, help="run one saved input of the one --only decoder, verbosely")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="  %(message)s", stream=sys.stderr)
    warnings.simplefilter(
        "ignore", RuntimeWarning
    )  # numpy's overflow notes on hostile numbers; outcomes are checked
    names = [n.strip() for n in args.only.split(",") if n.strip()]
    unknown = [n for n in names if n not in ORDER]
    if unknown:
        parser.error(f"unknown decoder {unknown[0]!r} (known: {', '.join(ORDER)})")
    if args.start and any(n not in TARGETS for n in names):
        parser.error(f"--start takes decoders of {', '.join(TARGETS)} only")
    ok = True
    with tempfile.TemporaryDirectory(
        prefix="orchard-fuzz-", dir="/dev/shm" if Path("/dev/shm").is_dir() else None
    ) as tmp:
        if args.replay is not None or args.file is not None:
            if len(names) != 1 or names[0] not in TARGETS:
                parser.error(f"--replay and --file take one --only of {', '.join(TARGETS)}")
            target = make_target(names[0], Path(tmp))
            data = (
                args.file.read_bytes()
                if args.file
                else target.generate(np.random.default_rng([args.seed, ORDER.index(names[0]), args.replay]))
            )
            signature, stats, _, tb = outcome(target, data)
            print(tb or f"no failure: {dict(stats)}")
            return 1 if signature else 0
        for name in names:
            t0 = time.perf_counter()
            r: FuzzResult
            if name in TARGETS:
                r = run_target(
                    make_target(name, Path(tmp)),
                    ORDER.index(name),
                    args.inputs,
                    args.seed,
                    args.out,
                    budget=args.budget,
                    start=args.start,
                )
            else:
                r = run_protocol(name, args.inputs, args.seed, args.out)
            print(
                "\n".join(report(f"{name} (seed {args.seed}, {time.perf_counter() - t0:.0f} s)", r)),
                flush=True,
            )
            ok &= r.ok
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())

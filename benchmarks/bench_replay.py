"""Replay on a long session: read/decode throughput and the time to report, beside bare mcap.

    python3 benchmarks/bench_replay.py [--minutes 60]

Generates a one-hour (default), 100 Hz session with SessionLog (every channel of a run, about
1050 messages per second of log), then, in the same run and on the same file:

- bare:    the mcap reader iterating every message (make_reader().iter_messages(); no payload decoding)
- scan:    read_session (metadata, channels, counts, truncation check)
- decoded: read_session + Session.iter_messages over every message, JSON decoded
- report:  what `orchard-hil replay` does: read_session + collect + report_session

Goals: decoded >= 200k messages/s; report <= 2x the bare iteration.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from _synthetic_session import write_synthetic_session
from mcap.reader import make_reader

from orchard_hil.log import read_session
from orchard_hil.replay import collect, report_session


def timed(fn):
    t0 = time.perf_counter()
    value = fn()
    return time.perf_counter() - t0, value


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=60.0, help="session length [min] (default 60)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "hour.mcap"
        t_gen, written = timed(lambda: write_synthetic_session(path, args.minutes * 60.0, progress=True))
        size = path.stat().st_size
        print(
            f"generated {written} messages, {args.minutes:g} min at 100 Hz, {size / 1e6:.0f} MB in "
            f"{t_gen:.1f} s "
            f"({t_gen / written * 1e6:.2f} us per message written)"
        )

        def bare() -> int:
            with open(path, "rb") as fh:
                return sum(1 for _ in make_reader(fh).iter_messages())

        t_bare, n_bare = timed(bare)
        t_scan, session = timed(lambda: read_session(path))
        t_dec, n_dec = timed(lambda: sum(1 for _ in read_session(path).iter_messages()))

        def report():
            s = read_session(path)
            return report_session(s, channels=collect(s))

        t_rep, rep = timed(report)
        assert n_bare == n_dec == session.message_count == written, (
            n_bare,
            n_dec,
            session.message_count,
            written,
        )
        assert rep.tracking is not None and rep.tracking.samples == round(args.minutes * 60 * 100)
        print(f"{'':34}{'time [s]':>10}{'k msg/s':>10}{'x bare':>9}")
        for name, t in (
            ("bare mcap iter_messages", t_bare),
            ("read_session (scan)", t_scan),
            ("read_session + decode all", t_dec),
            ("report (orchard-hil replay)", t_rep),
        ):
            print(f"  {name:<32}{t:10.2f}{n_bare / t / 1e3:10.0f}{t / t_bare:9.2f}")
        print(
            f"goals: decoded >= 200 k msg/s: {'met' if n_dec / t_dec >= 200e3 else 'MISSED'}; "
            f"report <= 2x bare: {'met' if t_rep <= 2 * t_bare else 'MISSED'} ({t_rep / t_bare:.2f}x)"
        )


if __name__ == "__main__":
    main()

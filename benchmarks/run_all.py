"""Run every benchmark, one after the other: ``python3 benchmarks/run_all.py [NAME ...]``.

Each benchmark measures ours beside a baseline in the same run and prints medians and ratios; run
them on a quiet machine (the figures of a shared, noisy box move a lot between runs, the ratios
less). ``NAME`` picks some by file stem without the ``bench_`` prefix, e.g. ``protocol tick``.
"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent


def main(argv: list[str]) -> int:
    benches = sorted(HERE.glob("bench_*.py"))
    if argv:
        wanted = {f"bench_{name}.py" for name in argv}
        unknown = wanted - {b.name for b in benches}
        if unknown:
            print(
                f"unknown benchmark(s): {', '.join(sorted(unknown))}; known: "
                f"{', '.join(b.stem[6:] for b in benches)}",
                file=sys.stderr,
            )
            return 2
        benches = [b for b in benches if b.name in wanted]
    failed = []
    for bench in benches:
        print(f"\n=== {bench.stem} ===", flush=True)
        t0 = time.monotonic()
        code = subprocess.call([sys.executable, str(bench)])
        print(f"--- {bench.stem}: exit {code}, {time.monotonic() - t0:.0f} s", flush=True)
        if code != 0:
            failed.append(bench.stem)
    if failed:
        print(f"\nfailed: {', '.join(failed)}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

"""Speed of the closed-loop runner (``orchard_hil.twin``): simulated seconds per wall second.

    python3 benchmarks/bench_twin.py [--scenario ci_short.toml] [--repeats 5]

Runs the scenario to the end of its trajectory, alternating the fast driver (``Tick.step`` called
directly) and the logged driver (the live ``RunSession`` on a simulated clock writing a session MCAP),
so a machine stall hits both alike. Prints the median simulated-per-wall ratio of each and their
ratio side by side.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
from pathlib import Path

from orchard_hil.trajectory import make_trajectory
from orchard_hil.twin import RunOptions, closed_loop, load

REPO = Path(__file__).resolve().parent.parent


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenario", default="ci_short.toml", help="file under configs/")
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    host, emu = load(args.scenario)
    duration = make_trajectory(host.trajectory, REPO / "configs").duration + 10.0
    fast: list[float] = []
    logged: list[float] = []
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(args.repeats):
            run = closed_loop(host, emu, duration=duration)
            fast.append(run.simulated_seconds / run.wall_seconds)
            path = Path(tmp) / f"s{k}.mcap"
            run_l = closed_loop(host, emu, RunOptions(duration=duration, log_path=path))
            logged.append(run_l.simulated_seconds / run_l.wall_seconds)
    f, g = statistics.median(fast), statistics.median(logged)
    print(
        f"{args.scenario}: {run.simulated_seconds:.2f} s simulated to '{run.final_reason}', "
        f"{len(run.outputs)} ticks, {args.repeats} repeats (medians)"
    )
    print(f"  fast driver   (Tick.step)               {f:6.1f} simulated s per wall s")
    print(f"  logged driver (RunSession + MCAP)       {g:6.1f} simulated s per wall s")
    print(f"  logged / fast wall time                 {f / g:6.2f}x")


if __name__ == "__main__":
    main()

"""Tick.step's cost in machine instructions, this tree beside older ones: a figure the load of a
shared machine does not move.

    git worktree add --detach /tmp/perf-old 0b0a63c
    python3 benchmarks/bench_tick_instructions.py --old /tmp/perf-old [DIR ...] [--seconds 10] [--replays 2]

Wall-clock and CPU times of a ~100 us tick on two cores shared with other work vary by +-30 % and
more from run to run (``bench_tick_ab.py`` prints them, alternating the trees). This counts the
instructions instead: one closed loop (``orchard_hil.twin.closed_loop``, the real Tick against the
emulator's World) is recorded with this tree, and each tree replays its TickInputs into fresh Ticks
of its own (``build_tick``, the tree first on ``sys.path``) in a process run under valgrind's
cachegrind, once with no replay and once with ``--replays`` (both after one warm-up replay, so a
first call's imports are not counted); the difference over the ticks replayed
is the instructions per tick of Tick.step (user space: Python, numpy, scipy, filterpy alike). An
instruction is not a nanosecond (a numpy call's memory traffic costs more per instruction than the
interpreter's loop), so the ratio is read beside the CPU-time ratios of ``bench_tick_ab.py``.
Needs valgrind (``apt-get install valgrind``); each tree takes about a minute on a quiet machine.
"""

from __future__ import annotations

import os
import pickle
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import _ab
from _ab import HERE


def child(tree: Path, scenario: str, inputs_path: Path, replays: int) -> None:
    """Replay the pickled TickInputs once to warm up, then ``replays`` times, each into a fresh Tick
    of ``tree``. The warm-up is in every run (the empty one too), so what is imported or built on a
    first call (scipy's lazily loaded linalg, ``_strptime``, caches) is not counted per tick."""
    sys.path[:0] = [str(tree)]
    from orchard_hil.config import load_host_config
    from orchard_hil.run.main import build_tick

    recorded = pickle.loads(inputs_path.read_bytes())
    host, _ = load_host_config(tree / "configs" / scenario)
    for _ in range(1 + replays):
        tick, _ = build_tick(host, tree / "configs")
        for inputs in recorded:
            tick.step(inputs)


def instructions(tree: Path, scenario: str, inputs_path: Path, replays: int) -> int:
    """Instructions (cachegrind's I refs) of a child process that replays ``replays`` times."""
    cmd = [
        "valgrind",
        "--tool=cachegrind",
        "--cache-sim=no",
        "--cachegrind-out-file=/dev/null",
        sys.executable,
        str(Path(__file__).resolve()),
        "--child",
        str(tree),
        "--scenario",
        scenario,
        "--inputs",
        str(inputs_path),
        "--replays",
        str(replays),
    ]
    env = dict(os.environ, PYTHONPATH=str(tree))
    done = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=tree, check=True)
    m = re.search(r"I\s+refs:\s+([\d,]+)", done.stderr)
    if m is None:
        raise SystemExit(f"no instruction count from valgrind for {tree}:\n{done.stderr[-2000:]}")
    return int(m.group(1).replace(",", ""))


def main() -> None:
    ap = _ab.parser(__doc__, Path("/tmp/perf-old"), "older worktree(s)")
    ap.add_argument("--replays", type=int, default=2, help="replays counted (beyond the empty run)")
    args = ap.parse_args()
    if args.child is not None:
        child(args.child, args.scenario, args.inputs, args.replays)
        return
    if shutil.which("valgrind") is None:
        print("skipped: valgrind is not installed (apt-get install valgrind)")
        return
    trees = list(_ab.sides(args.old).values())
    for tree in trees:
        if not (tree / "orchard_hil" / "run" / "main.py").is_file():
            print(f"skipped: no worktree at {tree} (git worktree add --detach {tree} 0b0a63c)")
            return
    per_tick: dict[Path, float] = {}
    with tempfile.TemporaryDirectory() as tmp:
        inputs_path = Path(tmp) / "inputs.pickle"
        host, n = _ab.record(args.scenario, args.seconds, inputs_path)
        print(
            f"{n} ticks of {args.scenario} at {host.loop.rate_hz:g} Hz recorded with this tree; Tick.step "
            f"replayed {args.replays} times per tree under cachegrind "
            f"(load average {os.getloadavg()[0]:.1f}, which does not change the counts)"
        )
        for tree in trees:
            t0 = time.perf_counter()
            empty = instructions(tree, args.scenario, inputs_path, 0)
            full = instructions(tree, args.scenario, inputs_path, args.replays)
            per_tick[tree] = (full - empty) / (args.replays * n)
            name = "new (this tree)" if tree == HERE else "old"
            print(
                f"  {name:16s} {tree!s:28s} {_ab.commit(tree):9s} {per_tick[tree]:10.0f} "
                f"instructions per tick ({time.perf_counter() - t0:.0f} s)",
                flush=True,
            )
    new = per_tick[HERE]
    for tree in trees[:-1]:
        print(f"  new / {_ab.commit(tree)}: {new / per_tick[tree]:.3f}")


if __name__ == "__main__":
    main()

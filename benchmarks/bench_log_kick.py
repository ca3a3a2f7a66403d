"""The session log's cost on the loop thread (ProcessLog), this tree beside an older commit's.

    git worktree add --detach /tmp/perf-head <commit>
    python3 benchmarks/bench_log_kick.py --old /tmp/perf-head [--seconds 10] [--rounds 2]

One closed loop (``orchard_hil.twin.closed_loop``) is recorded with this tree; each side, in a
process of its own with its tree first on ``sys.path``, computes the ticks' outputs with its own
Tick, then per tick queues what its ``RunSession`` logs (``benchmarks/bench_tick.py``'s
``log_tick`` of that tree) on its ProcessLog and kicks it, sleeping 1 ms after each tick so a
tick starts cold, as a live one does. Timed with the thread's CPU time (``time.thread_time_ns``:
what another process's use of the core cannot inflate): the queueing, the kick (pickling or
encoding, the pipe write) and both together; medians per round, the sides alternating.
"""

from __future__ import annotations

import argparse
import json
import os
import pickle
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent.parent


def child(tree: Path, inputs_path: Path, out_path: Path) -> None:
    sys.path[:0] = [str(tree), str(tree / "benchmarks")]
    import bench_tick

    from orchard_hil.config import load_host_config
    from orchard_hil.log.process import LogServer, ProcessLog
    from orchard_hil.run.main import build_tick, freeze_heap

    recorded = pickle.loads(inputs_path.read_bytes())
    host, _ = load_host_config(tree / "configs" / "ci_short.toml")
    tick, _ = build_tick(host, tree / "configs")
    outs = [tick.step(i) for i in recorded]
    rx = [bench_tick.rx_wire(i, k) for k, i in enumerate(recorded)]
    freeze_heap()
    cpu = time.thread_time_ns
    queue, kick = [], []
    with tempfile.TemporaryDirectory() as tmp, LogServer.start() as server:
        with ProcessLog(server, Path(tmp) / "kick.mcap") as log:
            for k, (inputs, out) in enumerate(zip(recorded, outs)):
                tx = bench_tick.encode_frames(out, k)
                c0 = cpu()
                bench_tick.log_tick(log, inputs, out, tx, rx[k])
                c1 = cpu()
                log.kick()
                c2 = cpu()
                queue.append(c1 - c0)
                kick.append(c2 - c1)
                time.sleep(0.001)
    out_path.write_text(json.dumps({"queue": queue, "kick": kick}))


def run_side(tree: Path, inputs_path: Path) -> dict[str, float]:
    with tempfile.NamedTemporaryFile(suffix=".json", delete=False) as f:
        out = Path(f.name)
    cmd = [sys.executable, str(Path(__file__).resolve()), "--child", str(tree), "--inputs", str(inputs_path)]
    subprocess.run(
        [*cmd, "--out", str(out)], check=True, env=dict(os.environ, PYTHONPATH=str(tree)), cwd=tree
    )
    data: dict[str, Any] = json.loads(out.read_text())
    out.unlink()
    both = [q + k for q, k in zip(data["queue"], data["kick"])]
    return {
        "queue": statistics.median(data["queue"]) / 1e3,
        "kick": statistics.median(data["kick"]) / 1e3,
        "both": statistics.median(both) / 1e3,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--old", type=Path, required=False, default=Path("/tmp/perf-head"))
    ap.add_argument("--seconds", type=float, default=10.0, help="[s] simulated closed loop to record")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--child", type=Path, help=argparse.SUPPRESS)
    ap.add_argument("--inputs", type=Path, help=argparse.SUPPRESS)
    ap.add_argument("--out", type=Path, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child is not None:
        child(args.child, args.inputs, args.out)
        return
    from orchard_hil.twin import closed_loop, load

    old = args.old.resolve()
    if not (old / "orchard_hil" / "log" / "process.py").is_file():
        print(f"skipped: no worktree of an older commit with a ProcessLog at {old}")
        return
    host, emu = load("ci_short.toml")
    run = closed_loop(host, emu, duration=args.seconds)
    results: dict[str, list[dict[str, float]]] = {"old": [], "new": []}
    loads = []
    with tempfile.TemporaryDirectory() as tmp:
        inputs_path = Path(tmp) / "inputs.pickle"
        inputs_path.write_bytes(pickle.dumps(run.inputs))
        for r in range(args.rounds):
            order = (("old", old), ("new", HERE)) if r % 2 == 0 else (("new", HERE), ("old", old))
            for name, tree in order:
                results[name].append(run_side(tree, inputs_path))
            loads.append(os.getloadavg()[0])
    print(
        f"{len(run.inputs)} ticks, {args.rounds} rounds, old {old}, new {HERE}; loop-thread CPU time per "
        f"tick [us], medians over rounds (load average {min(loads):.1f}-{max(loads):.1f})"
    )
    print(f"  {'':28s} {'old':>8s} {'new':>8s} {'new/old':>8s}")
    for key, label in (("queue", "queueing the tick's log"), ("kick", "kick"), ("both", "both")):
        o = statistics.median(x[key] for x in results["old"])
        n = statistics.median(x[key] for x in results["new"])
        print(f"  {label:28s} {o:8.1f} {n:8.1f} {n / o:8.2f}")


if __name__ == "__main__":
    main()

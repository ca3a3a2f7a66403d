"""The session log's cost on the loop thread (ProcessLog), this tree beside an older commit's.

    git worktree add --detach /tmp/perf-head <commit>
    python3 benchmarks/bench_log_kick.py --old /tmp/perf-head [DIR ...] [--seconds 10] [--rounds 2]

One closed loop (``orchard_hil.twin.closed_loop``) is recorded with this tree; each side, in a
process of its own with its tree first on ``sys.path``, computes the ticks' outputs with its own
Tick, then per tick queues what its ``RunSession`` logs (``benchmarks/bench_tick.py``'s
``log_tick`` of that tree) on its ProcessLog and kicks it, sleeping 1 ms after each tick so a
tick starts cold, as a live one does. Timed with the thread's CPU time (``time.thread_time_ns``:
what another process's use of the core cannot inflate): the queueing, the kick (pickling or
encoding, the pipe write) and both together; medians per round, the sides alternating.
"""

from __future__ import annotations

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

import _ab
from _ab import HERE


def child(tree: Path, scenario: str, inputs_path: Path, out_path: Path) -> None:
    sys.path[:0] = [str(tree), str(tree / "benchmarks")]
    import bench_tick

    from orchard_hil.config import load_host_config
    from orchard_hil.log.process import LogServer, ProcessLog
    from orchard_hil.run.main import build_tick, freeze_heap

    recorded = pickle.loads(inputs_path.read_bytes())
    host, _ = load_host_config(tree / "configs" / scenario)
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


def run_side(tree: Path, scenario: str, inputs_path: Path) -> dict[str, float]:
    with tempfile.NamedTemporaryFile(suffix=".json", delete=False) as f:
        out = Path(f.name)
    cmd = [sys.executable, str(Path(__file__).resolve()), "--child", str(tree), "--scenario", scenario]
    cmd += ["--inputs", str(inputs_path)]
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
    ap = _ab.parser(__doc__, Path("/tmp/perf-head"), "worktree(s) of older commits with a ProcessLog")
    ap.add_argument("--rounds", type=int, default=2)
    args = ap.parse_args()
    if args.child is not None:
        child(args.child, args.scenario, args.inputs, args.out)
        return
    trees = _ab.sides(args.old)
    for tree in trees.values():
        if not (tree / "orchard_hil" / "log" / "process.py").is_file():
            print(f"skipped: no worktree of an older commit with a ProcessLog at {tree}")
            return
    with tempfile.TemporaryDirectory() as tmp:
        inputs_path = Path(tmp) / "inputs.pickle"
        _, ticks = _ab.record(args.scenario, args.seconds, inputs_path)
        results, loads = _ab.alternate(
            trees, args.rounds, lambda tree: run_side(tree, args.scenario, inputs_path)
        )
    olds = [name for name in trees if name != "new"]
    print(
        f"{ticks} ticks of {args.scenario}, {args.rounds} rounds, "
        + ", ".join(f"{name} {trees[name]}" for name in olds)
        + f", new {HERE}; loop-thread CPU time per tick [us], medians over rounds "
        f"(load average {min(loads):.1f}-{max(loads):.1f})"
    )
    print(
        f"  {'':28s}"
        + "".join(f" {name:>8s}" for name in trees)
        + "".join(f" {'new/' + n:>8s}" for n in olds)
    )
    for key, label in (("queue", "queueing the tick's log"), ("kick", "kick"), ("both", "both")):
        med = {name: statistics.median(x[key] for x in results[name]) for name in trees}
        print(
            f"  {label:28s}"
            + "".join(f" {med[name]:8.1f}" for name in trees)
            + "".join(f" {med['new'] / med[n]:8.2f}" for n in olds)
        )


if __name__ == "__main__":
    main()

"""The in-process tick of this tree against an older commit's, side by side in one run.

    git worktree add --detach /tmp/perf-old 0b0a63c
    python3 benchmarks/bench_tick_ab.py --old /tmp/perf-old [/tmp/other-old ...] [--seconds 10] [--rounds 6]

One closed loop (``orchard_hil.twin.closed_loop``: the real Tick against the emulator's World, at
the scenario's rate) is recorded once with this tree; its TickInputs are replayed, tick by tick, into a
fresh Tick of each tree, each in a process of its own started with that tree first on ``sys.path``
(``build_tick`` and ``benchmarks/bench_tick.py``'s logging of that tree, so each side logs what its
``RunSession`` logs). The trees (one or more old ones and this one) run one after the other, the
order reversed every round, so a stall of the shared machine hits all alike.

Per tick, as ``orchard-hil run`` does it: ``Tick.step``, the encoding of the frames it sends
(codec + framing) and the queueing of its session-log records on the tree's writer (a ProcessLog
after the heap is frozen where the tree has them, as its ``run`` does; else a BackgroundLog), whose
writer thread drains them between ticks. Printed: per side the medians over rounds of each round's median
and p99 [us], of the ticks with GNSS bytes, and the ratio new / old of each round (median of the
ratios, and the ratio of the medians), with the load average of the machine. The step's CPU time of
the thread (``time.thread_time_ns``) is printed too: on a loaded machine it leaves out the time the
process waited for a core; and, least disturbed by the machine's load, the median over ticks of
each tick's least CPU time over three more replays of Tick.step alone.
"""

from __future__ import annotations

import contextlib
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


def percentile(xs: list[float], q: float) -> float:
    ordered = sorted(xs)
    return ordered[min(len(ordered) - 1, max(0, int(round(q / 100.0 * len(ordered) + 0.5)) - 1))]


def child(tree: Path, scenario: str, inputs_path: Path, out_path: Path, best_of: int = 3) -> None:
    """Replay the pickled TickInputs into this tree's Tick; write per-tick times [ns] as JSON."""
    sys.path[:0] = [str(tree), str(tree / "benchmarks")]
    import bench_tick  # the tree's own: its log_tick is what its RunSession logs

    from orchard_hil.config import load_host_config
    from orchard_hil.log import SessionLog
    from orchard_hil.log.background import BackgroundLog
    from orchard_hil.run.main import build_tick

    recorded = pickle.loads(inputs_path.read_bytes())
    host, _ = load_host_config(tree / "configs" / scenario)
    tick, _ = build_tick(host, tree / "configs")
    rx = [bench_tick.rx_wire(i, k) for k, i in enumerate(recorded)]
    clock, cpu = time.perf_counter_ns, time.thread_time_ns
    step, encode, queue, gnss, step_cpu = [], [], [], [], []
    try:  # as the tree's run does: its heap frozen, its log written by a process of its own
        from orchard_hil.log.process import LogServer, ProcessLog
        from orchard_hil.run.main import freeze_heap

        as_run = True
    except ImportError:  # an older tree: a BackgroundLog, nothing frozen
        as_run = False
    with tempfile.TemporaryDirectory() as tmp, contextlib.ExitStack() as stack:
        if as_run:
            freeze_heap()
            server = stack.enter_context(LogServer.start())
            bg: Any = stack.enter_context(ProcessLog(server, Path(tmp) / "ab.mcap"))
        else:
            bg = stack.enter_context(BackgroundLog(stack.enter_context(SessionLog(Path(tmp) / "ab.mcap"))))
        for k, inputs in enumerate(recorded):
            c0 = cpu()
            t0 = clock()
            out = tick.step(inputs)
            t1 = clock()
            step_cpu.append(cpu() - c0)
            tx = bench_tick.encode_frames(out, k)
            t2 = clock()
            bench_tick.log_tick(bg, inputs, out, tx, rx[k])
            bg.kick()
            t3 = clock()
            step.append(t1 - t0)
            encode.append(t2 - t1)
            queue.append(t3 - t2)
            gnss.append(bool(inputs.gnss))
            deadline = t0 + 2_000_000  # the loop's sleep, alike for both sides: a writer drains
            while clock() < deadline:  # meanwhile, and a writer process keeps pace with the ticks
                time.sleep(0.0002)
    # Tick.step alone, the inputs replayed into fresh Ticks ``best_of`` times: per tick the least
    # CPU time of the replays (what a stall of the shared machine cannot inflate)
    best = [float("inf")] * len(recorded)
    for _ in range(best_of):
        fresh, _ = build_tick(host, tree / "configs")
        for k, inputs in enumerate(recorded):
            c0 = cpu()
            fresh.step(inputs)
            best[k] = min(best[k], cpu() - c0)
    out_path.write_text(
        json.dumps(
            {"step": step, "encode": encode, "queue": queue, "gnss": gnss, "step_cpu": step_cpu, "best": best}
        )
    )


def run_side(tree: Path, scenario: str, inputs_path: Path) -> dict[str, Any]:
    with tempfile.NamedTemporaryFile(suffix=".json", delete=False) as f:
        out = Path(f.name)
    env = dict(os.environ, PYTHONPATH=str(tree))
    cmd = [sys.executable, str(Path(__file__).resolve()), "--child", str(tree), "--scenario", scenario]
    subprocess.run([*cmd, "--inputs", str(inputs_path), "--out", str(out)], check=True, env=env, cwd=tree)
    data = json.loads(out.read_text())
    out.unlink()
    return data


def figures(data: dict[str, Any]) -> dict[str, float]:
    loop = [s + e + q for s, e, q in zip(data["step"], data["encode"], data["queue"])]
    gnss = [x for x, g in zip(loop, data["gnss"]) if g]
    return {
        "step_p50": statistics.median(data["step"]) / 1e3,
        "step_p99": percentile(data["step"], 99) / 1e3,
        "step_cpu_p50": statistics.median(data["step_cpu"]) / 1e3,
        "step_best_p50": statistics.median(data["best"]) / 1e3,
        "queue_p50": statistics.median(data["queue"]) / 1e3,
        "queue_gnss_p50": statistics.median(q for q, g in zip(data["queue"], data["gnss"]) if g) / 1e3
        if any(data["gnss"])
        else float("nan"),
        "loop_p50": statistics.median(loop) / 1e3,
        "loop_p99": percentile(loop, 99) / 1e3,
        "gnss_tick_p50": statistics.median(gnss) / 1e3 if gnss else float("nan"),
    }


def main() -> None:
    ap = _ab.parser(
        __doc__,
        Path("/tmp/perf-old"),
        "worktree(s) of older commits; each is compared with this tree, all alternating in one run",
    )
    ap.add_argument("--rounds", type=int, default=6)
    args = ap.parse_args()
    if args.child is not None:
        child(args.child, args.scenario, args.inputs, args.out)
        return
    trees = _ab.sides(args.old)
    for name, tree in trees.items():
        if name != "new" and not (tree / "orchard_hil" / "run" / "main.py").is_file():
            print(
                f"skipped: no worktree of the older commit at {tree} "
                f"(git worktree add --detach {tree} 0b0a63c)"
            )
            return
    names = list(trees)
    olds = {name: tree for name, tree in trees.items() if name != "new"}

    def report(r: int, results: dict[str, list[dict[str, float]]], load: float) -> None:
        n = results["new"][-1]
        print(
            f"  round {r + 1}: Tick.step p50 "
            + ", ".join(f"{name} {results[name][-1]['step_p50']:.1f} us" for name in names)
            + ", ratio "
            + ", ".join(
                f"new/{name} {n['step_p50'] / results[name][-1]['step_p50']:.2f}"
                for name in names
                if name != "new"
            )
            + f" (load {load:.1f})",
            flush=True,
        )

    with tempfile.TemporaryDirectory() as tmp:
        inputs_path = Path(tmp) / "inputs.pickle"
        host, ticks = _ab.record(args.scenario, args.seconds, inputs_path)
        print(
            f"{ticks} ticks of {args.scenario} at {host.loop.rate_hz:g} Hz, recorded with this tree; "
            + ", ".join(f"{name} {tree} ({_ab.commit(tree)})" for name, tree in olds.items())
            + f", new {HERE} ({_ab.commit(HERE)}; uncommitted changes count); "
            f"{args.rounds} rounds, sides alternating"
        )
        side = lambda tree: figures(run_side(tree, args.scenario, inputs_path))  # noqa: E731
        results, loads = _ab.alternate(trees, args.rounds, side, report)
    print(
        f"medians over rounds [us] (shared machine: load average {statistics.median(loads):.1f} "
        f"median, {min(loads):.1f}-{max(loads):.1f}; all sides under the same load)"
    )
    labels = {
        "step_p50": "Tick.step p50",
        "step_p99": "Tick.step p99",
        "step_cpu_p50": "Tick.step CPU time p50",
        "step_best_p50": "Tick.step CPU, best of 3 per tick, p50",
        "queue_p50": "log: queue + kick p50",
        "queue_gnss_p50": "log: queue + kick p50, GNSS ticks",
        "loop_p50": "loop thread p50 (step+encode+queue)",
        "loop_p99": "loop thread p99",
        "gnss_tick_p50": "ticks with GNSS bytes, p50",
    }
    for name in names:
        if name == "new":
            continue
        print(f"  {'':40s} {name:>9s} {'new':>9s} {'new/' + name:>8s} {'median of per-round ratios':>27s}")
        for key, label in labels.items():
            old_med = statistics.median(x[key] for x in results[name])
            new_med = statistics.median(x[key] for x in results["new"])
            per_round = statistics.median(b[key] / a[key] for a, b in zip(results[name], results["new"]))
            print(f"  {label:40s} {old_med:9.1f} {new_med:9.1f} {new_med / old_med:8.2f} {per_round:27.2f}")


if __name__ == "__main__":
    main()

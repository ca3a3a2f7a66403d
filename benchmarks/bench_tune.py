"""Speed of ``orchard-hil tune``: one trial's simulated seconds per wall second, trials per minute with
1 and 2 local processes, and the Ray path's overhead against local processes on the same machine.

    python3 benchmarks/bench_tune.py [--config configs/tune_heavy.toml] [--chassis configs/chassis_heavy.toml]
                                     [--trials 4] [--repeats 1] [--no-ray]

1. The runs of one trial (the config's [tune] scenarios x search seeds x conditions) through the
   closed loop, each timed alone: simulated seconds per wall second per run (median) and for the trial.
2. ``--trials`` trials of the same candidate (the starting config, enqueued, so every trial costs the
   same) in a fresh SQLite study: with 1 worker process, with 2, and as 2 Ray tasks on a local Ray
   instance (single-machine mode, 127.0.0.1, 2 CPUs) that the benchmark starts and stops. The wall
   time counts from the workers' start to the last trial (process start-up and imports included;
   Ray's cluster start is reported apart). Reported side by side as trials per minute and ratios.
"""

from __future__ import annotations

import argparse
import logging
import os
import statistics
import tempfile
import time
from pathlib import Path

import optuna

from orchard_hil.tune.evaluate import Problem
from orchard_hil.tune.study import Poller, WorkerSpec, open_study, run_local, run_ray
from orchard_hil.twin import closed_loop

REPO = Path(__file__).resolve().parent.parent


def trial_speed(problem: Problem) -> tuple[list[float], float, float, float]:
    """(per-run simulated/wall ratios, the trial's simulated seconds, its wall seconds, its CPU seconds:
    on a shared machine the CPU time is what this process got, so simulated / CPU is the speed of
    one process with a core of its own)."""
    ratios, sim, wall, cpu = [], 0.0, 0.0, 0.0
    for case in problem.cases(problem.host, problem.tune.seeds):
        c0 = time.process_time()
        run = closed_loop(case.host, case.emulator, duration=case.duration, base_dir=problem.path.parent)
        cpu += time.process_time() - c0
        ratios.append(run.simulated_seconds / run.wall_seconds)
        sim += run.simulated_seconds
        wall += run.wall_seconds
    return ratios, sim, wall, cpu


def study_wall(problem: Problem, spec: WorkerSpec, workers: int, ray_address: str | None) -> float:
    """Wall seconds for ``spec.trials`` trials of the starting candidate with ``workers`` workers."""
    study = open_study(problem, spec, create=True)
    start = problem.space.start_params()
    assert start is not None
    for _ in range(spec.trials - len(study.trials)):  # the study enqueued the start once already
        study.enqueue_trial(start)
    specs = [WorkerSpec(**{**spec.__dict__, "worker": i, "kill_with_parent": True}) for i in range(workers)]
    poller = Poller(study, lambda t: None)
    t0 = time.perf_counter()
    if ray_address is None:
        run_local(specs, poller)
    else:
        run_ray(ray_address, specs, poller)
    wall = time.perf_counter() - t0
    finished = [t for t in study.trials if t.state.is_finished()]
    assert len(finished) >= spec.trials, (len(finished), spec.trials)
    return wall


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--config", type=Path, default=REPO / "configs" / "tune_heavy.toml")
    ap.add_argument("--chassis", type=Path, default=REPO / "configs" / "chassis_heavy.toml")
    ap.add_argument("--trials", type=int, default=4, help="trials per study")
    ap.add_argument("--repeats", type=int, default=1, help="runs of each measurement (medians)")
    ap.add_argument("--no-ray", action="store_true", help="skip the Ray measurement")
    ap.add_argument("--speed-only", action="store_true", help="only the one-trial speed")
    args = ap.parse_args()
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    overrides = {"pruner": {"kind": "none"}}
    problem = Problem.load(args.config, chassis=args.chassis, tune_overrides=overrides)
    rate = problem.host.loop.rate_hz

    ratios, sim, wall, cpu = trial_speed(problem)
    print(
        f"{args.config.name} with {args.chassis.name}: one trial = {len(ratios)} runs, {sim:.1f} s simulated"
    )
    print(f"  runs: {', '.join(f'{r:.1f}' for r in ratios)} simulated s per wall s at {rate:g} Hz")
    print(
        f"  one trial: {sim / wall:.1f} simulated s per wall s "
        f"(median run {statistics.median(ratios):.1f}x; goal >= 100x)"
    )
    print(
        f"  one trial: {sim / cpu:.1f} simulated s per CPU s of this process "
        f"(load average {os.getloadavg()[0]:.1f})"
    )
    if args.speed_only:
        return

    ray_ctx = None
    ray_start = 0.0
    if not args.no_ray:
        os.environ["RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"] = "0"  # single-machine mode: 127.0.0.1 only
        import ray

        t0 = time.perf_counter()
        ray_ctx = ray.init(
            address="local",
            num_cpus=2,
            include_dashboard=False,
            object_store_memory=80 * 1024 * 1024,
            logging_level=logging.WARNING,
        )
        ray_start = time.perf_counter() - t0
    walls: dict[str, list[float]] = {"1 process": [], "2 processes": [], "2 Ray tasks": []}
    try:
        with tempfile.TemporaryDirectory() as tmp:
            for rep in range(args.repeats):
                for name, workers, address in (
                    ("1 process", 1, None),
                    ("2 processes", 2, None),
                    ("2 Ray tasks", 2, ray.get_runtime_context().gcs_address if ray_ctx else None),
                ):
                    if name.endswith("Ray tasks") and ray_ctx is None:
                        continue
                    spec = WorkerSpec(
                        config=args.config.resolve(),
                        chassis=args.chassis.resolve(),
                        tune_overrides=overrides,
                        storage=f"sqlite:///{tmp}/{rep}-{workers}-{bool(address)}.db",
                        study="bench",
                        trials=args.trials,
                    )
                    walls[name].append(study_wall(problem, spec, workers, address))
    finally:
        if ray_ctx is not None:
            import ray

            ray.shutdown()
    print(f"{args.trials} trials of the same candidate, {args.repeats} repeat(s) (medians):")
    med = {k: statistics.median(v) for k, v in walls.items() if v}
    for name, w in med.items():
        print(f"  {name:<13} {w:7.1f} s wall   {60.0 * args.trials / w:6.2f} trials per minute")
    if "2 processes" in med:
        print(f"  2 processes / 1 process throughput       {med['1 process'] / med['2 processes']:5.2f}x")
    if "2 Ray tasks" in med:
        print(
            f"  2 Ray tasks / 2 processes wall time      {med['2 Ray tasks'] / med['2 processes']:5.2f}x "
            f"(Ray overhead; the local Ray instance took {ray_start:.1f} s to start, not counted)"
        )
    print(f"  machine: {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f} at the end")


if __name__ == "__main__":
    main()

"""Controller step cost and closed-loop simulation speed on the paper's sine.

    python3 benchmarks/bench_controller.py [--repeats N]

Prints medians over interleaved repeats, each beside a baseline measured in the same run:
- step time [us] of every controller, against a null controller that only builds its ControlOutput
  (the floor of any Python controller behind this interface); goal: < 30 us;
- simulated seconds per wall second of ``simulate`` on the paper sine at 1 kHz and 100 Hz, against
  the same loop with the null controller (plant, reference and recording only); goal: >= 50x at 1 kHz.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

from orchard_hil.control import (
    Controller,
    ControllerConfig,
    ControlOutput,
    Diagnostics,
    Pose,
    controller_names,
    make_controller,
)
from orchard_hil.sim import simulate
from orchard_hil.trajectory import ReferenceSample, paper_sine

STEP_GOAL_US = 30.0
SIM_GOAL = 50.0


class NullController:
    """Returns the reference's feed-forward: the cost of the interface itself."""

    name = "null (baseline)"

    def reset(self) -> None:
        pass

    def applied(self, v: float, w: float) -> tuple[bool, bool]:
        return False, False

    def step(self, pose: Pose, ref: ReferenceSample, dt: float) -> ControlOutput:
        return ControlOutput(
            ref.v,
            ref.w,
            Diagnostics(
                pose.x - ref.x,
                pose.y - ref.y,
                0.0,
                0.0,
                0.0,
                0.0,
                0.0,
                0.0,
                0.0,
                ref.theta,
                0.0,
                ref.vx,
                ref.vy,
            ),
        )


def inputs(n: int, h: float) -> list[tuple[Pose, ReferenceSample]]:
    """Poses and references of a real closed-loop run (so every branch sees realistic values)."""
    traj = paper_sine()
    run = simulate(make_controller(ControllerConfig()), traj, rate=1.0 / h, duration=n * h)
    return [
        (Pose(float(x), float(y), float(th)), traj.sample(float(t)))
        for t, x, y, th in zip(run.t, run.x, run.y, run.theta)
    ]


def step_time_us(controller: Controller, data: list[tuple[Pose, ReferenceSample]], h: float) -> float:
    controller.reset()
    step = controller.step
    t0 = time.perf_counter_ns()
    for pose, ref in data:
        step(pose, ref, h)
    return (time.perf_counter_ns() - t0) / len(data) / 1e3


def sim_speed(controller, rate: float, duration: float) -> float:
    t0 = time.perf_counter()
    simulate(controller, paper_sine(duration), rate=rate, duration=duration)
    return duration / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=9)
    args = ap.parse_args()
    h = 0.01  # [s]
    data = inputs(2000, h)
    traj = paper_sine()
    names = controller_names()
    controllers = [make_controller(ControllerConfig().named(n), traj.path_points(0.05)) for n in names]
    baseline = NullController()
    everything: list[Controller] = [baseline, *controllers]
    samples: dict[str, list[float]] = {c.name: [] for c in everything}
    for _ in range(args.repeats):  # interleaved, so a machine stall hits all alike
        for c in everything:
            samples[c.name].append(step_time_us(c, data, h))
    base = statistics.median(samples[baseline.name])
    print(
        "load average (1, 5, 15 min): "
        + ", ".join(f"{v:.2f}" for v in os.getloadavg())
        + f" on {os.cpu_count()} cores"
    )
    print(f"controller step, median of {args.repeats} x {len(data)} steps (paper sine inputs, dt = {h} s)")
    print(f"  {'controller':24s} {'us/step':>8s} {'x baseline':>11s} {'x goal 30us':>12s}")
    for name, values in samples.items():
        med = statistics.median(values)
        print(f"  {name:24s} {med:8.2f} {med / base:11.2f} {med / STEP_GOAL_US:12.2f}")

    print(
        "\nclosed loop on the paper sine (20 s), simulated s per wall s, median of "
        f"{max(3, args.repeats // 3)} runs"
    )
    print(f"  {'rate':>7s} {'controller':24s} {'x real time':>12s} {'vs baseline':>12s} {'goal':>6s}")
    for rate in (1000.0, 100.0):
        runs: dict[str, list[float]] = {baseline.name: [], "Improved DPRL-TVITSMC": []}
        for _ in range(max(3, args.repeats // 3)):
            runs[baseline.name].append(sim_speed(baseline, rate, 20.0))
            runs["Improved DPRL-TVITSMC"].append(sim_speed(make_controller(ControllerConfig()), rate, 20.0))
        b = statistics.median(runs[baseline.name])
        for name, values in runs.items():
            med = statistics.median(values)
            goal = f"{SIM_GOAL:.0f}x" if rate == 1000.0 else ""
            print(f"  {rate:5.0f}Hz {name:24s} {med:12.1f} {med / b:12.2f} {goal:>6s}")


if __name__ == "__main__":
    main()

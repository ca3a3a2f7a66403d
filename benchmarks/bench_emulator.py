"""Emulator cost and pacing, each beside a baseline measured in the same run.

1. World.step: wall time to simulate 1 s (1 kHz physics, telemetry, IMU noise, NMEA at 10 Hz),
   beside the bare physics.step loop at the same rate; the real-time factor is what the server
   has to spare at its tick.
2. Pacing: 2 s of 500 Hz ticks with the emulator's Pacer (absolute deadlines, skip after a stall)
   beside a plain ``time.sleep(period)`` loop: tick count and drift against the wall clock.

Run: python3 benchmarks/bench_emulator.py
"""

from __future__ import annotations

import statistics
import time

from emulator import physics
from emulator.config import EmulatorConfig
from emulator.pacing import Pacer
from emulator.world import World
from protocols.messages import Control, ControlAction, DriveCommand

REPEATS = 7
SIM_SECONDS = 1.0  # [s] simulated per repeat


def time_world(config: EmulatorConfig) -> float:
    world = World(config)
    world.receive(Control(ControlAction.ENABLE))
    start = time.perf_counter()
    for k in range(round(SIM_SECONDS * 500)):  # a 500 Hz server tick
        if k % 10 == 0:
            world.receive(DriveCommand(0.6, 0.3), counter=k % 16)
        world.step(0.002)
        world.outputs()
    return time.perf_counter() - start


def time_bare_physics(config: EmulatorConfig) -> float:
    chassis = config.chassis
    h = 1.0 / chassis.physics_rate
    state = physics.ChassisState(0.0, 0.0, 0.0)
    left, right = physics.wheel_speeds(0.6, 0.3, chassis.track_width)
    start = time.perf_counter()
    for _ in range(round(SIM_SECONDS * chassis.physics_rate)):
        state, _ = physics.step(state, left, right, 0.0, h, chassis)
    return time.perf_counter() - start


def pace(rate: float, duration: float, absolute: bool) -> tuple[int, float, str]:
    """(ticks run, drift [s] of the last tick behind its deadline, a note)."""
    period = 1.0 / rate
    n = round(duration * rate)
    start = time.monotonic()
    if absolute:
        pacer = Pacer(rate)
        start = pacer.start
        ticks = 0
        while True:
            now = pacer.wait()
            ticks += 1
            if now - start >= duration:
                break
        stats = pacer.stats
        deadline = start + (stats.ticks + stats.skipped) * period
        return ticks, now - deadline, f"{stats.skipped} skipped in {stats.stalls} stalls"
    for _ in range(n):
        time.sleep(period)
    return n, time.monotonic() - start - duration, "none skipped"


def main() -> None:
    config = EmulatorConfig()
    world = [time_world(config) for _ in range(REPEATS)]
    bare = [time_bare_physics(config) for _ in range(REPEATS)]
    w, b = statistics.median(world), statistics.median(bare)
    print(
        f"World.step, {SIM_SECONDS:g} s simulated at {config.chassis.physics_rate:g} Hz physics "
        f"(median of {REPEATS}):"
    )
    print(
        f"  World (physics + firmware + sensors + NMEA): {w * 1e3:7.1f} ms  real-time factor "
        f"{SIM_SECONDS / w:6.1f}x"
    )
    print(
        f"  bare physics.step loop (baseline)          : {b * 1e3:7.1f} ms  real-time factor "
        f"{SIM_SECONDS / b:6.1f}x"
    )
    print(f"  ratio World / bare physics                 : {w / b:7.2f}")
    rate, duration = config.server.tick_rate, 2.0
    print(f"pacing {duration:g} s at {rate:g} Hz ({round(rate * duration)} deadlines):")
    for name, absolute in (("Pacer (absolute deadlines)   ", True), ("time.sleep(period) (baseline)", False)):
        ticks, drift, note = pace(rate, duration, absolute)
        print(f"  {name}: {ticks} ticks run ({note}), last tick {drift * 1e3:6.2f} ms behind its deadline")


if __name__ == "__main__":
    main()

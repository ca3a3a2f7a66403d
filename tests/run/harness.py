"""In-process closed loop for tests: the real tick against the emulator's World on a simulated clock.

No threads, no ptys: the World's telemetry is handed to the tick as it would arrive, one tick later
the tick's commands reach the World. Everything is seeded, so runs are reproducible. The same tick
runs live in ``orchard_hil.run.session``; the end-to-end tests cover the transport in between.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

from emulator.config import EmulatorConfig, load_emulator_config
from emulator.world import World
from orchard_hil.config import HostConfig, load_host_config
from orchard_hil.run.main import build_tick
from orchard_hil.run.tick import (
    GnssChunk,
    ImuSample,
    OdometrySample,
    StatusSample,
    Tick,
    TickInputs,
    TickOutput,
)
from protocols.messages import Control, DriveCommand, Imu, Status, Version, WheelOdometry

REPO = Path(__file__).resolve().parents[2]


@dataclass
class ClosedLoopRun:
    inputs: list[TickInputs] = field(default_factory=list)
    outputs: list[TickOutput] = field(default_factory=list)
    truth: list[tuple[float, float, float, float]] = field(default_factory=list)  # (t, x, y, theta)
    tick: Tick | None = None
    trajectory: object = None

    @property
    def commands(self) -> list[tuple[float, float]]:
        return [(o.v, o.w) for o in self.outputs]


def load(scenario: str, **overrides) -> tuple[HostConfig, EmulatorConfig]:
    path = REPO / "configs" / scenario
    host, _ = load_host_config(path, overrides)
    return host, load_emulator_config(path)


def closed_loop(
    host: HostConfig,
    emu: EmulatorConfig,
    *,
    duration: float,
    silence_after: float | None = None,
    corrupt_odometry_at: float | None = None,
    stop_at: float | None = None,
) -> ClosedLoopRun:
    """Run tick + World for ``duration`` [s] of simulated time at the host's loop rate.

    ``silence_after``: from then on no telemetry reaches the host (a cut cable).
    ``corrupt_odometry_at``: one odometry sample becomes NaN at that time (a sensor glitch).
    ``stop_at``: the operator presses Ctrl-C then.
    """
    tick, trajectory = build_tick(host, REPO / "configs")
    world = World(emu)
    period = 1.0 / host.loop.rate_hz
    run = ClosedLoopRun(tick=tick, trajectory=trajectory)
    pending: list[object] = []
    t = 0.0
    for k in range(int(round(duration / period))):
        # the world advances to the tick time, collecting what the chassis sends meanwhile
        odo, imu, status, gnss = [], [], [], []
        for _ in range(10):
            world.step(period / 10)
            for out in world.outputs():
                ts = world.t
                if silence_after is not None and ts >= silence_after:
                    continue
                if isinstance(out, bytes):
                    gnss.append(GnssChunk(ts, out))
                elif isinstance(out, WheelOdometry):
                    vl = (
                        math.nan
                        if corrupt_odometry_at is not None and abs(ts - corrupt_odometry_at) < 0.005
                        else out.v_left
                    )
                    odo.append(OdometrySample(ts, vl, out.v_right))
                elif isinstance(out, Imu):
                    imu.append(ImuSample(ts, out.yaw_rate, out.accel_x, out.accel_y))
                elif isinstance(out, Status):
                    status.append(
                        StatusSample(
                            ts, int(out.mode), int(out.faults), out.battery_voltage, out.last_command_counter
                        )
                    )
        t = world.t
        inputs = TickInputs(
            t=t,
            dt=period,
            odometry=tuple(odo),
            imu=tuple(imu),
            status=tuple(status),
            gnss=tuple(gnss),
            handshake_ok=True,
            stop_requested=stop_at is not None and t >= stop_at,
        )
        out = tick.step(inputs)
        for message in pending:
            world.receive(message, counter=k & 0xF)
        pending = ([Control(out.control)] if out.control is not None else []) + [DriveCommand(out.v, out.w)]
        run.inputs.append(inputs)
        run.outputs.append(out)
        tr = world.truth
        run.truth.append((tr.t, tr.x, tr.y, tr.theta))
        if tick.supervisor.finished:
            break
    return run


__all__ = ["ClosedLoopRun", "Version", "closed_loop", "load"]

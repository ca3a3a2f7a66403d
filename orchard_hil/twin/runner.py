"""The closed loop in one process: the real host tick against the emulator's World on a simulated clock.

The host side is exactly what ``orchard-hil run`` builds (:func:`orchard_hil.run.main.build_tick`);
the chassis side is the emulator's :class:`emulator.world.World` (physics, firmware, encoders, IMU,
GNSS receiver). No threads, no ptys, no wall clock: the World advances one tick period in
``substeps`` steps, what the chassis sent meanwhile reaches the tick with its simulated arrival time,
and every message crosses the wire codec both ways (the host sees the quantised values a real link
delivers). A tick's commands reach the World at the ``command_delay``-th next tick (default 1, as the
tests have always run it; 0 delivers them at once, as a serial link does within a millisecond).
Everything random is drawn from the emulator's seed, so a run is reproducible bit for bit.

Two drivers share that chassis side:

- :func:`closed_loop` calls ``Tick.step`` directly (fast: the tests, the what-if re-run, the tuner);
- with ``RunOptions.log_path`` it runs the live session code itself
  (:class:`orchard_hil.run.session.RunSession`) on a simulated :class:`~orchard_hil.run.clock.LoopClock`,
  so the session MCAP holds the same records, through the same ``SessionLog`` and metadata, as one
  written by ``orchard-hil run``, at simulated times. Both drivers give the same commands.

Offline tools import this module; ``orchard-hil run`` never does (it must not import ``emulator``).
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple, cast

from emulator.config import EmulatorConfig, load_emulator_config
from emulator.world import World
from orchard_hil.config import HostConfig, load_host_config
from orchard_hil.errors import OrchardHilError
from orchard_hil.run.console import Console
from orchard_hil.run.main import build_tick, session_metadata_records
from orchard_hil.run.rate import TickTiming
from orchard_hil.run.session import RunSession, StopFlags
from orchard_hil.run.supervisor import State
from orchard_hil.run.tick import (
    GnssChunk,
    ImuSample,
    OdometrySample,
    StatusSample,
    Tick,
    TickInputs,
    TickOutput,
)
from orchard_hil.trajectory.base import Trajectory
from protocols import codec
from protocols.configfile import to_dict
from protocols.e2e import E2ETracker
from protocols.framing import encode_frame
from protocols.link.base import LinkCounters, Received
from protocols.messages import Control, DriveCommand, Imu, Message, Status, Version, WheelOdometry

NS = 1_000_000_000


class TwinError(OrchardHilError):
    """A closed-loop run or a what-if re-run that cannot be done (one line for the CLI)."""


@dataclass(frozen=True)
class RunOptions:
    """How one closed-loop run goes. Times are simulated session seconds."""

    duration: float  # [s] simulated time to run at most (the run also ends when the supervisor has)
    silence_after: float | None = None  # [s] from then on no telemetry reaches the host (a cut cable)
    corrupt_odometry_at: float | None = None  # [s] the odometry sample then carries NaN (a glitch)
    stop_at: float | None = None  # [s] the operator presses Ctrl-C then
    substeps: int = 10  # World steps per tick period (telemetry arrival-time resolution)
    command_delay: int = 1  # [ticks] a tick's command reaches the chassis at the k-th next tick (0: at once)
    log_path: Path | None = None  # write the session MCAP there, as ``orchard-hil run`` would
    resolved: Mapping[str, Any] | None = None  # the resolved config for the log's metadata
    command: str = "twin"  # the command line recorded in the log's metadata
    start_unix_ns: int | None = None  # log time of session time 0 (default: the wall clock at start)
    yaw_disturbance: Callable[[float], float] | None = None  # extra d(t) [rad/s] on the World's yaw rate
    tick_periods: Sequence[float] | None = None  # [s] each tick's time since the previous one (a
    #   logged session's timing: its stalls and skipped ticks); past its end, the nominal period
    tracking_tick: int | None = None  # index into tick_periods of the logged session's first tracking
    #   tick: when this run starts tracking, its ticks go on from there, so the session's stalls fall at
    #   the same trajectory time however long this run took to start
    speed_disturbance: Callable[[float], float] | None = None  # extra [m/s] on the World's ground speed
    on_tracking: Callable[[float], None] | None = None  # called once, with the time [s] of the first
    #   tracking tick (a disturbance put back on the trajectory's clock aligns itself there)

    def __post_init__(self) -> None:
        if not (self.duration > 0 and math.isfinite(self.duration)):
            raise TwinError(f"duration: must be > 0 [s], got {self.duration}")
        if self.substeps < 1:
            raise TwinError(f"substeps: must be >= 1, got {self.substeps}")
        if self.command_delay < 0:
            raise TwinError(f"command_delay: must be >= 0 ticks, got {self.command_delay}")


class TruthPose(NamedTuple):
    """The emulator's true pose after a tick's period: t [s], x, y [m] ENU, theta [rad]."""

    t: float
    x: float
    y: float
    theta: float


@dataclass
class ClosedLoopRun:
    """What one closed-loop run produced, one entry per tick."""

    tick: Tick
    trajectory: Trajectory
    inputs: list[TickInputs] = field(default_factory=list)
    outputs: list[TickOutput] = field(default_factory=list)
    truth: list[TruthPose] = field(default_factory=list)
    log_path: Path | None = None
    wall_seconds: float = 0.0  # [s] wall-clock time the run took

    @property
    def commands(self) -> list[tuple[float, float]]:
        """(v [m/s], w [rad/s]) sent per tick."""
        return [(o.v, o.w) for o in self.outputs]

    @property
    def final_state(self) -> State:
        return self.tick.supervisor.state

    @property
    def final_reason(self) -> str:
        return self.tick.supervisor.reason

    @property
    def simulated_seconds(self) -> float:
        return self.inputs[-1].t if self.inputs else 0.0


def load(scenario: str | Path, **overrides: Any) -> tuple[HostConfig, EmulatorConfig]:
    """Host and emulator config of a scenario file (a path, or a name under the repository's configs/)."""
    path = Path(scenario)
    if not path.is_file():
        path = CONFIGS / path
    host, _ = load_host_config(path, overrides)
    return host, load_emulator_config(path)


CONFIGS = Path(__file__).resolve().parents[2] / "configs"


class SimChassis:
    """The emulated robot seen from the host: telemetry out with arrival times, commands in.

    Telemetry crosses the wire codec (encode, then decode with an E2E check, as a link does); the raw
    frames are kept for a session log when ``keep_raw``.
    """

    def __init__(
        self, emu: EmulatorConfig, period: float, options: RunOptions, keep_raw: bool = False
    ) -> None:
        self.world = World(
            emu, yaw_disturbance=options.yaw_disturbance, speed_disturbance=options.speed_disturbance
        )
        self.period = period
        self.options = options
        self.keep_raw = keep_raw
        self._tx_counter: dict[type, int] = {}
        self._rx_counter: dict[type, int] = {}
        self._e2e = E2ETracker()
        self._in_flight: list[list[tuple[Message, int]]] = [[] for _ in range(options.command_delay)]
        self.raw: list[tuple[str, float, bytes]] = []  # (direction, t [s], wire bytes)
        self.frames_in = 0
        self.frames_out = 0

    @property
    def t(self) -> float:
        return self.world.t

    def send(self, message: Message) -> None:
        """A host message sent now; it reaches the chassis ``command_delay`` ticks later, as the wire
        carries it (quantised by the codec, with its rolling counter)."""
        can_id, data = self._encode(message, self._tx_counter)
        decoded, counter = codec.decode(can_id, data)
        if self.options.command_delay == 0:
            self.world.receive(decoded, counter=counter)
        else:
            self._in_flight[-1].append((decoded, counter))
        self.frames_out += 1
        if self.keep_raw:
            self.raw.append(("tx", self.world.t, encode_frame(can_id, data)))

    def deliver(self) -> None:
        """Called once per tick, after the tick and before its sends: hand the oldest tick's messages
        to the chassis and open the slot for this tick's."""
        if not self._in_flight:
            return
        for message, counter in self._in_flight.pop(0):
            self.world.receive(message, counter=counter)
        self._in_flight.append([])

    @staticmethod
    def _encode(message: Message, counters: dict[type, int]) -> tuple[int, bytes]:
        kind = type(message)
        counter = counters.get(kind, 0)
        counters[kind] = (counter + 1) & 0xF
        return codec.encode(message, counter)

    def advance(self, period: float | None = None) -> tuple[list[Received], list[GnssChunk]]:
        """Step the World one period (``period`` [s], default the nominal one, in steps no longer
        than the nominal period's substeps); return what reached the host meanwhile (arrival order)."""
        opts = self.options
        world = self.world
        span = self.period if period is None else period
        n = max(1, int(math.ceil(span / (self.period / opts.substeps) - 1e-9)))
        h = span / n
        received: list[Received] = []
        gnss: list[GnssChunk] = []
        for _ in range(n):
            world.step(h)
            ts = world.t
            outputs = world.outputs()
            if opts.silence_after is not None and ts >= opts.silence_after:
                continue
            for out in outputs:
                if isinstance(out, bytes):
                    gnss.append(GnssChunk(ts, out))
                    continue
                if (
                    isinstance(out, WheelOdometry)
                    and opts.corrupt_odometry_at is not None
                    and abs(ts - opts.corrupt_odometry_at) < 0.005
                ):
                    # the glitch is in the host's hands: the wire cannot carry a NaN
                    received.append(self._received(out, ts, corrupt=True))
                    continue
                received.append(self._received(out, ts))
        return received, gnss

    def _received(self, message: Message, ts: float, corrupt: bool = False) -> Received:
        can_id, data = self._encode(message, self._rx_counter)
        decoded, counter = codec.decode(can_id, data)
        if corrupt and isinstance(decoded, WheelOdometry):
            decoded = WheelOdometry(math.nan, decoded.v_right)
        verdict = self._e2e.check(can_id, counter)
        self.frames_in += 1
        if self.keep_raw:
            self.raw.append(("rx", ts, encode_frame(can_id, data)))
        return Received(decoded, counter, verdict, ts, can_id, data)

    def truth(self) -> TruthPose:
        tr = self.world.truth
        return TruthPose(tr.t, tr.x, tr.y, tr.theta)


def tick_inputs(
    t: float, dt: float, received: list[Received], gnss: list[GnssChunk], stop: bool
) -> TickInputs:
    """The tick's inputs from what arrived, as ``RunSession.collect`` builds them."""
    odo, imu, status, versions = [], [], [], []
    for r in received:
        m = r.message
        if isinstance(m, Version):
            versions.append(r.t_arrival)
        elif isinstance(m, WheelOdometry):
            odo.append(OdometrySample(r.t_arrival, m.v_left, m.v_right))
        elif isinstance(m, Imu):
            imu.append(ImuSample(r.t_arrival, m.yaw_rate, m.accel_x, m.accel_y))
        elif isinstance(m, Status):
            status.append(
                StatusSample(
                    r.t_arrival,
                    int(m.mode),
                    int(m.faults),
                    m.battery_voltage,
                    m.last_command_counter,
                    m.command_age,
                )
            )
    return TickInputs(
        t=t,
        dt=dt,
        odometry=tuple(odo),
        imu=tuple(imu),
        status=tuple(status),
        gnss=tuple(gnss),
        handshake_ok=True,
        stop_requested=stop,
        versions=tuple(versions),
    )


def _commands(out: TickOutput) -> list[Message]:
    sent: list[Message] = [Control(out.control)] if out.control is not None else []
    sent.append(DriveCommand(out.v, out.w))
    return sent


def closed_loop(
    host: HostConfig,
    emu: EmulatorConfig,
    options: RunOptions | None = None,
    *,
    base_dir: Path | None = None,
    **option_values: Any,
) -> ClosedLoopRun:
    """Run the host tick against the World for ``options.duration`` [s] of simulated time, or until
    the supervisor has finished. ``option_values`` build the :class:`RunOptions` when ``options`` is
    not given (``closed_loop(host, emu, duration=20.0, stop_at=5.0)``). ``base_dir``: where the
    config's relative paths (waypoint files) are resolved; default the repository's configs/."""
    opts = options if options is not None else RunOptions(**option_values)
    base = base_dir if base_dir is not None else CONFIGS
    if opts.log_path is not None:
        return _logged_loop(host, emu, opts, base)
    wall0 = time.perf_counter()
    tick, trajectory = build_tick(host, base)
    period = 1.0 / host.loop.rate_hz
    chassis = SimChassis(emu, period, opts)
    run = ClosedLoopRun(tick=tick, trajectory=trajectory)
    periods = opts.tick_periods if opts.tick_periods is not None else ()
    k = 0
    tracking = False
    while chassis.t < opts.duration - 0.5 * period:
        dt = periods[k] if k < len(periods) else period
        k += 1
        received, gnss = chassis.advance(dt)
        t = chassis.t
        inputs = tick_inputs(t, dt, received, gnss, opts.stop_at is not None and t >= opts.stop_at)
        out = tick.step(inputs)
        if not tracking and tick.supervisor.state in (State.TRACKING, State.DEGRADED):
            tracking = True
            if opts.on_tracking is not None:
                opts.on_tracking(t)
            if opts.tracking_tick is not None and periods:
                k = opts.tracking_tick + 1
        chassis.deliver()
        for message in _commands(out):
            chassis.send(message)
        run.inputs.append(inputs)
        run.outputs.append(out)
        run.truth.append(chassis.truth())
        if tick.supervisor.finished:
            break
    run.wall_seconds = time.perf_counter() - wall0
    return run


# -- the logged driver: the live session code on a simulated clock --------------------------------


class _SimSchedule:
    """The tick schedule of a simulated session: each ``wait`` lets one period pass on the chassis."""

    def __init__(self, chassis: SimChassis, link: _SimLink, flags: StopFlags, opts: RunOptions) -> None:
        self.chassis = chassis
        self.link = link
        self.flags = flags
        self.opts = opts
        self.k = 0
        self.last = int(round(opts.duration / chassis.period))

    def wait(self) -> TickTiming:
        chassis, opts = self.chassis, self.opts
        self.link.received, self.link.gnss = chassis.advance()
        t = chassis.t
        if opts.stop_at is not None and t >= opts.stop_at:
            self.flags.stop.set()
        self.k += 1
        if self.k > self.last:  # the simulated time is up: stop at once, as a second Ctrl-C does
            self.flags.stop.set()
            self.flags.hard_stop.set()
        return TickTiming(index=self.k - 1, deadline=t, woke=t, dt=chassis.period, wake_error=0.0, skipped=0)


class _SimClock:
    def __init__(self, chassis: SimChassis) -> None:
        self.chassis = chassis
        self.schedule_for: _SimSchedule | None = None

    def now(self) -> float:
        return self.chassis.t

    def schedule(self, period: float, spin: float) -> _SimSchedule:
        assert self.schedule_for is not None
        return self.schedule_for

    def request_realtime(self, priority: int) -> tuple[bool, str]:
        # every deadline of a simulated clock is met: nothing to ask the kernel for
        return True, "simulated clock (closed-loop runner, no real-time scheduling)"


@dataclass
class _SimGnssChunk:
    t_arrival: float
    data: bytes


class _SimLink:
    """The link as ``RunSession`` uses it (poll, send, counters), wired to the simulated chassis."""

    def __init__(self, chassis: SimChassis, session: list[RunSession]) -> None:
        self.chassis = chassis
        self.session = session
        self.received: list[Received] = []
        self.gnss: list[GnssChunk] = []

    def _tap(self) -> None:
        if self.session:
            for direction, t, data in self.chassis.raw:
                self.session[0].tap(direction, t, data)
        self.chassis.raw.clear()

    def poll(self) -> list[Received]:
        self._tap()
        out, self.received = self.received, []
        return out

    def send(self, message: Message) -> None:
        self.chassis.send(message)
        self._tap()

    @property
    def counters(self) -> LinkCounters:
        c = self.chassis
        return LinkCounters(frames_in=c.frames_in, frames_out=c.frames_out)


class _SimGnss:
    def __init__(self, link: _SimLink) -> None:
        self.link = link

    def poll(self) -> list[_SimGnssChunk]:
        out = [_SimGnssChunk(c.t, c.data) for c in self.link.gnss]
        self.link.gnss = []
        return out


def _recorder(run: ClosedLoopRun, chassis: SimChassis) -> Callable[[TickInputs, TickOutput], None]:
    """The session's ``after_step``: keep every input, output and true pose for the run's result."""

    def after_step(inputs: TickInputs, out: TickOutput) -> None:
        chassis.deliver()  # as the fast driver: after the tick, before the session sends its commands
        run.inputs.append(inputs)
        run.outputs.append(out)
        run.truth.append(chassis.truth())

    return after_step


def _logged_loop(host: HostConfig, emu: EmulatorConfig, opts: RunOptions, base: Path) -> ClosedLoopRun:
    from orchard_hil.log import SessionLog

    assert opts.log_path is not None
    wall0 = time.perf_counter()
    tick, trajectory = build_tick(host, base)
    period = 1.0 / host.loop.rate_hz
    chassis = SimChassis(emu, period, opts, keep_raw=True)
    run = ClosedLoopRun(tick=tick, trajectory=trajectory, log_path=opts.log_path)
    flags = StopFlags()
    holder: list[RunSession] = []
    link = _SimLink(chassis, holder)
    clock = _SimClock(chassis)
    clock.schedule_for = _SimSchedule(chassis, link, flags, opts)
    t0_unix_ns = opts.start_unix_ns if opts.start_unix_ns is not None else time.time_ns()
    resolved = dict(opts.resolved) if opts.resolved is not None else to_dict(host)
    version = codec.version_message()
    metadata = session_metadata_records(
        resolved,
        command=opts.command,
        started_utc=_dt.datetime.fromtimestamp(t0_unix_ns / NS, _dt.UTC).isoformat(),
        t0_mono_ns=0,
        t0_unix_ns=t0_unix_ns,
        port="simulated",
        gnss_port="simulated",
        version=version,
    )
    with SessionLog(opts.log_path, metadata=metadata, flush_interval=host.log.flush_interval) as log:
        session = RunSession(
            config=host,
            tick=tick,
            log=log,
            console=Console(quiet=True),
            flags=flags,
            reference_path=[(float(x), float(y), 0.0) for x, y in trajectory.path_points(0.1)],
            t0=0.0,
            t0_unix_ns=t0_unix_ns,
            clock=clock,
            after_step=_recorder(run, chassis),
        )
        holder.append(session)
        session.run(link, cast(Any, _SimGnss(link)), [])
    run.wall_seconds = time.perf_counter() - wall0
    return run


def with_seed(emu: EmulatorConfig, seed: int) -> EmulatorConfig:
    """``emu`` with another seed for every random draw."""
    return dataclasses.replace(emu, seed=seed)


__all__ = [
    "ClosedLoopRun",
    "RunOptions",
    "SimChassis",
    "TruthPose",
    "TwinError",
    "Version",
    "closed_loop",
    "load",
    "tick_inputs",
    "with_seed",
]

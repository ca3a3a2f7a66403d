"""The live run: open the links, shake hands, then run the tick at a fixed rate and log everything.

This module is the thin shell around :class:`orchard_hil.run.tick.Tick`: it owns the clock, the
threads (the link's reader, the GNSS reader), the signals and the session log. Nothing here computes
a command; everything it feeds the tick is logged on ``/tick/inputs`` so that a re-run reproduces it.
"""

from __future__ import annotations

import dataclasses
import math
import signal
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import FrameType
from typing import TYPE_CHECKING, Any, Protocol

from orchard_hil.errors import OrchardHilError
from orchard_hil.log import schemas as fox
from orchard_hil.log.records import (
    FIX,
    POSE,
    TF,
    ChassisStatusRecord,
    EventRecord,
    ImuRecord,
    LoopTimingRecord,
    OdometryRecord,
    Record,
    TrackingRecord,
    write_payload,
    write_record,
    write_values,
)
from orchard_hil.log.sink import LogSink
from orchard_hil.run.clock import LoopClock, WallClock
from orchard_hil.run.console import Console, status_line
from orchard_hil.run.gnss_port import Chunk, GnssPort
from orchard_hil.run.gnss_prefetch import GnssPrefetch
from orchard_hil.run.rate import FixedRateSchedule, LoopStats, TickTiming, request_realtime
from orchard_hil.run.supervisor import State, Transition
from orchard_hil.run.tick import (
    AUTH_NOTE,
    GnssChunk,
    ImuSample,
    OdometrySample,
    StatusSample,
    Tick,
    TickInputs,
    TickOutput,
    rows_json,
)
from protocols import codec
from protocols.link import Link, LinkCounters, Received, open_link
from protocols.messages import (
    Control,
    ControlAction,
    DriveCommand,
    FaultBits,
    Imu,
    Message,
    Status,
    Version,
    WheelOdometry,
)

if TYPE_CHECKING:
    from orchard_hil.config import HostConfig
    from orchard_hil.log.sink import QueuedSink

NS = 1_000_000_000


def write_tick_output(log: LogSink, out: TickOutput, t_ns: int, log_ns: Callable[[float], int]) -> None:
    """One tick's output on the log at ``t_ns`` [ns]: its records, the GNSS fixes it parsed (as
    Foxglove LocationFix at their own times, ``log_ns`` mapping session seconds to log time) and,
    once the estimate is ready, the pose (``/pose``, ``/tf``)."""
    many: Callable[[int, list[Record]], None] | None = getattr(log, "write_records", None)
    if many is not None:
        many(t_ns, out.records)
    else:
        for record in out.records:
            write_record(log, t_ns, record)
    for fix in out.fixes:
        fix_ns = log_ns(fix.t)
        alt = fix.alt if math.isfinite(fix.alt) else 0.0
        write_values(log, FIX, fix_ns, (fix_ns, fix.lat, fix.lon, alt, fix.sigma_east, fix.sigma_north))
    est = out.estimate
    if est.ready:
        pose = (t_ns, est.x, est.y, est.theta)
        write_values(log, POSE, t_ns, pose)
        write_values(log, TF, t_ns, pose)


def write_tick_inputs(log: LogSink, inputs: TickInputs, t_ns: int) -> None:
    """``/tick/inputs`` at ``t_ns`` [ns]: as plain rows to a log whose writer process builds it
    (``write_call``), else :meth:`TickInputs.to_json` (deferred where the sink defers)."""
    call: Callable[..., None] | None = getattr(log, "write_call", None)
    if call is not None:
        call("/tick/inputs", t_ns, rows_json, inputs.rows())
    else:
        write_payload(log, "/tick/inputs", t_ns, inputs.to_json)


class SessionLink(Protocol):
    """What the loop needs of the chassis link: a :class:`protocols.link.Link`, or the closed-loop
    runner's simulated chassis (``orchard_hil.twin``)."""

    def poll(self) -> list[Received]: ...

    def send(self, message: Message) -> None: ...

    @property
    def counters(self) -> LinkCounters: ...


class TrackingStats:
    """Running tracking-error / heading figures over the tracking phase (after ``transient`` seconds).

    The tracking error is the lateral offset from the reference point of the same instant (the
    replay report's ``tracking_error_rms``), not the distance to the path that ``emulate --check``
    scores as cross-track: a robot on the path but behind its reference point has one here."""

    def __init__(self, transient: float = 0.0) -> None:
        self.transient = transient
        self.t_start: float | None = None
        self.n = 0
        self.sum_xte2 = 0.0
        self.max_xte = 0.0
        self.sum_he2 = 0.0
        self.last: TrackingRecord | None = None

    def add(self, t: float, tracking: TrackingRecord) -> None:
        if self.t_start is None:
            self.t_start = t
        self.last = tracking
        if t - self.t_start < self.transient:
            return
        xte, he = tracking.cross_track, tracking.theta_e
        self.n += 1
        self.sum_xte2 += xte * xte
        self.max_xte = max(self.max_xte, abs(xte))
        self.sum_he2 += he * he

    def summary(self) -> dict[str, float]:
        if self.last is None:
            return {}
        n = max(self.n, 1)
        return {
            "tracking error RMS [m]": math.sqrt(self.sum_xte2 / n) if self.n else math.nan,
            "tracking error max [m]": self.max_xte if self.n else math.nan,
            "heading error RMS [rad]": math.sqrt(self.sum_he2 / n) if self.n else math.nan,
            "final position error [m]": math.hypot(self.last.x_e, self.last.y_e),
        }


@dataclass
class RunResult:
    """What a finished session reports."""

    log_path: Path
    final_state: State
    final_reason: str
    stats: dict[str, Any]
    link: dict[str, Any]
    tracking: dict[str, float] = field(default_factory=dict)
    scheduler: str = ""


class StopFlags:
    """Set from signal handlers and the operator's keyboard; read once per tick."""

    def __init__(self) -> None:
        self.stop = threading.Event()
        self.hard_stop = threading.Event()
        self.resume = threading.Event()

    def on_signal(self, signum: int, frame: FrameType | None) -> None:
        if self.stop.is_set():
            self.hard_stop.set()  # a second Ctrl-C: zero at once
        self.stop.set()


def handshake(
    link: Link, timeout: float, now: Callable[[], float] = time.monotonic
) -> tuple[Version, list[Received]]:
    """Ask the chassis for its Version and check its fingerprint against ours.

    Returns the Version and the other messages received meanwhile (the first tick gets them).
    Raises LinkError if the chassis does not answer (naming AUTH when its Status reports that it
    dropped our frames as failing authentication), FingerprintMismatch if it speaks another spec.
    """
    from protocols.errors import LinkError

    pending: list[Received] = []
    deadline = now() + timeout
    next_request = 0.0
    while True:
        t = now()
        if t >= deadline:
            if any(isinstance(r.message, Status) and r.message.faults & FaultBits.AUTH for r in pending):
                # it talks, but drops our requests: a key mismatch, not a wiring fault
                raise LinkError(f"the chassis did not send its Version within {timeout:g} s: {AUTH_NOTE}")
            raise LinkError(
                f"the chassis did not send its Version within {timeout:g} s "
                "(wrong port, wrong baud rate, or firmware not running?)"
            )
        if t >= next_request:
            link.send(Control(ControlAction.REQUEST_VERSION))
            next_request = t + 0.5
        got = link.recv(timeout=min(0.1, max(0.0, deadline - t)))
        if got is None:
            continue
        if isinstance(got.message, Version):
            codec.check_version(got.message)
            return got.message, pending
        pending.append(got)


def hand_over(
    prefetched: list[Chunk], parsed: int, polled: list[Chunk], hold: float, now: float, tick_holds: bool
) -> tuple[list[Chunk], list[Chunk]]:
    """The GNSS chunks a tick takes, and those kept for the next waits (``[gnss] idle_parse_hold``).

    ``prefetched``: the chunks taken while waiting, the first ``parsed`` of them wholly parsed;
    ``polled``: those read since. Everything goes to the tick, unless a prefetched chunk is not
    wholly parsed, arrived (``t_arrival``, monotonic [s]) less than ``hold`` [s] before ``now``, and
    the tick is not holding GNSS data back for its time base (``tick_holds``, Eq. D17): then the
    tick takes the parsed ones, and that chunk, every one after it and the polled ones wait, in
    order. ``hold`` 0 never holds."""
    held = prefetched[parsed:]
    if not held or tick_holds or now - held[0].t_arrival >= hold:
        return prefetched + polled, []
    return prefetched[:parsed], held + polled


class RawCapture:
    """The link's raw-bytes hook: its reader threads append every chunk, the loop thread logs them.

    Made before the link is opened (the link takes it as its ``tap``) and inactive until a
    :class:`RunSession` takes it: the handshake's bytes are not logged, as before a session exists.
    """

    def __init__(self) -> None:
        self._chunks: deque[tuple[str, float, bytes]] = deque()
        self.active = False

    def __call__(self, direction: str, t: float, data: bytes) -> None:
        if self.active:
            self._chunks.append((direction, t, bytes(data)))

    def take(self) -> Iterator[tuple[str, float, bytes]]:
        """(direction, monotonic arrival [s], bytes) of every chunk captured so far, oldest first."""
        chunks = self._chunks
        while chunks:
            yield chunks.popleft()


#: the driven path keeps an EKF pose once the robot has moved this far from the last kept one [m]
DRIVEN_PATH_SPACING = 0.05
#: the periodic /path/driven message holds the latest poses only (600 x 0.05 m: the last ~30 m),
#: so its size stays bounded however long the session; the full path is written once at the end
DRIVEN_PATH_WINDOW = 600
#: [s] between /path/driven messages and between /link/counters snapshots
PERIODIC_INTERVAL = 1.0


@dataclass
class _LoopState:
    """What the loop carries from one tick to the next besides the tick itself."""

    driven: list[tuple[float, float, float]] = field(default_factory=list)  # thinned EKF poses
    next_status: float = 0.0  # [s] session time of the next console status line
    next_counters: float = 0.0  # [s] ... of the next /link/counters snapshot
    next_path: float = PERIODIC_INTERVAL  # [s] ... of the next /path/driven


class RunSession:
    """One session against one chassis. ``run()`` returns when the supervisor has stopped the robot.

    A loop iteration: :meth:`_read` (poll the links, log what arrived, build the tick's inputs), the
    tick, :meth:`_send`, :meth:`_log_tick`, :meth:`_announce` (console), :meth:`_log_periodic`,
    :meth:`_log_timing`, :meth:`_show_status`, :meth:`_check_log`; :meth:`_should_stop` ends it and
    :meth:`_finish` leaves the chassis at rest and disabled.
    """

    def __init__(
        self,
        *,
        config: HostConfig,
        tick: Tick,
        log: LogSink,
        console: Console,
        flags: StopFlags | None = None,
        on_fault: str = "exit",
        reference_path: Sequence[tuple[float, float, float]] | None = None,
        raw: RawCapture | None = None,
        t0: float | None = None,
        t0_unix_ns: int | None = None,
        clock: LoopClock | None = None,
        after_step: Callable[[TickInputs, TickOutput], None] | None = None,
    ) -> None:
        self.cfg = config
        self.tick = tick
        # called with each tick's inputs and output before its commands are sent (the closed-loop
        # twin keeps them and lets its simulated chassis take the link's bytes there)
        self.after_step = after_step
        self.log = log
        self.console = console
        self.flags = flags or StopFlags()
        self.on_fault = on_fault
        self.reference_path = reference_path
        self.raw = raw if raw is not None else RawCapture()
        self.raw.active = True
        self.stats = LoopStats()
        self.tracking = TrackingStats(config.check.transient)
        self.clock: LoopClock = clock or WallClock()
        self.t0 = self.clock.now() if t0 is None else t0  # [s] session time 0, monotonic clock
        self.t0_unix_ns = time.time_ns() if t0_unix_ns is None else t0_unix_ns  # log time of session time 0
        self._prefetch: GnssPrefetch | None = None  # the tick's GNSS decoder, parsing ahead (idle_parse)
        self._prefetched: list[Chunk] = []  # chunks parsed while waiting, for the next tick's inputs
        self._held_ticks = 0  # ticks that left a chunk not wholly parsed to the next wait

    # -- time ---------------------------------------------------------------------------------------
    def session_time(self, mono: float) -> float:
        return mono - self.t0

    def log_ns(self, t_session: float) -> int:
        return self.t0_unix_ns + int(round(t_session * NS))

    def tap(self, direction: str, t: float, data: bytes) -> None:
        """Called by the link's threads for every raw chunk; logged by the loop thread."""
        self.raw(direction, t, data)

    # -- one tick's inputs --------------------------------------------------------------------------
    def collect(
        self, received: list[Received], chunks: Sequence[Chunk], t: float, dt: float, handshake_ok: bool
    ) -> TickInputs:
        odo, imu, status, versions = [], [], [], []
        for r in received:
            ts = self.session_time(r.t_arrival)
            m = r.message
            if isinstance(m, WheelOdometry):
                odo.append(OdometrySample(ts, m.v_left, m.v_right))
                write_record(
                    self.log, self.log_ns(ts), OdometryRecord(m.v_left, m.v_right, r.counter, r.verdict.name)
                )
            elif isinstance(m, Imu):
                imu.append(ImuSample(ts, m.yaw_rate, m.accel_x, m.accel_y))
                write_record(self.log, self.log_ns(ts), ImuRecord(m.yaw_rate, m.accel_x, m.accel_y))
            elif isinstance(m, Status):
                status.append(
                    StatusSample(
                        ts,
                        int(m.mode),
                        int(m.faults),
                        m.battery_voltage,
                        m.last_command_counter,
                        m.command_age,
                    )
                )
                write_record(
                    self.log,
                    self.log_ns(ts),
                    ChassisStatusRecord(
                        m.mode.name, int(m.faults), m.battery_voltage, m.last_command_counter, m.command_age
                    ),
                )
            elif isinstance(m, Version):
                versions.append(ts)  # the answer to a timed request (Eq. D12a), or unasked for
                if not self.tick.version_requested:
                    text = f"chassis sent Version {m.major}.{m.minor} fingerprint {m.fingerprint:#010x}"
                    text += " mid-run"
                    write_record(self.log, self.log_ns(ts), EventRecord("warning", text))
        gnss = tuple(GnssChunk(self.session_time(c.t_arrival), c.data) for c in chunks)
        return TickInputs(
            t=t,
            dt=dt,
            odometry=tuple(odo),
            imu=tuple(imu),
            status=tuple(status),
            gnss=gnss,
            handshake_ok=handshake_ok,
            stop_requested=self.flags.stop.is_set(),
            resume_requested=self._take_resume(),
            versions=tuple(versions),
        )

    def _take_resume(self) -> bool:
        if self.flags.resume.is_set():
            self.flags.resume.clear()
            return True
        return False

    def drain_raw(self) -> None:
        for direction, t, data in self.raw.take():
            topic = "/raw/chassis/rx" if direction == "rx" else "/raw/chassis/tx"
            self.log.write_raw(topic, self.log_ns(self.session_time(t)), data)

    # -- the loop -----------------------------------------------------------------------------------
    def run(
        self,
        link: SessionLink,
        gnss: GnssPort | None,
        pending: list[Received],
        background: QueuedSink | None = None,
    ) -> RunResult:
        """Track until the supervisor has stopped the robot. ``background``: the queued writer
        (BackgroundLog or ProcessLog) behind ``self.log`` (kicked after each tick; a write error
        there stops the robot)."""
        period = 1.0 / self.cfg.loop.rate_hz
        scheduler = self._start()
        sched = self.clock.schedule(period, self.cfg.loop.spin)
        if (
            self.cfg.gnss.idle_parse
            and isinstance(gnss, GnssPort)
            and isinstance(self.clock, WallClock)
            and isinstance(self.tick, Tick)
        ):
            self._prefetch = GnssPrefetch(self.tick.gnss_input)
            self.tick.gnss_input = self._prefetch
            port = gnss
            sched = FixedRateSchedule(
                period,
                time.monotonic,
                time.sleep,
                spin=self.cfg.loop.spin,
                idle=lambda deadline: self._idle(port, deadline),
            )
        state = _LoopState()
        while True:
            timing = sched.wait()
            c0, u0 = time.perf_counter(), time.thread_time()
            t = self.session_time(timing.woke)
            inputs = self._read(link, gnss, pending, t, timing.dt)
            pending = []
            out = self.tick.step(inputs)
            if self.after_step is not None:
                self.after_step(inputs, out)
            v, w = (0.0, 0.0) if self.flags.hard_stop.is_set() else (out.v, out.w)
            self._send(link, out.control, v, w, t)
            t_ns = self.log_ns(t)
            self._log_tick(inputs, out, t, t_ns, state)
            self._announce(t, out.transition)
            self.drain_raw()
            self._log_periodic(link, t, t_ns, state)
            if background is not None:
                background.kick()  # the log takes the tick's records (a ProcessLog: encoded, piped)
            compute, cpu = time.perf_counter() - c0, time.thread_time() - u0
            self.stats.record(timing, compute, period)
            self._log_timing(t_ns, timing, compute, cpu)
            self._show_status(link, t, timing, out, v, w, state)
            if background is not None:
                self._check_log(background)
            if self._should_stop():
                break
        return self._finish(link, state, scheduler)

    # -- the parts of the loop ----------------------------------------------------------------------
    def _start(self) -> str:
        """Ask for real-time scheduling and log the answer and the reference path; the scheduler text."""
        granted, scheduler = self.clock.request_realtime(self.cfg.loop.realtime_priority)
        t_ns = self.log_ns(0.0)
        write_record(self.log, t_ns, EventRecord("info" if granted else "warning", f"scheduler: {scheduler}"))
        threads = ", ".join(f"{t.name}={t.native_id}" for t in threading.enumerate() if t.native_id)
        write_record(self.log, t_ns, EventRecord("info", f"threads: {threads}"))  # for profilers: name=tid
        if granted and isinstance(self.clock, WallClock):
            write_record(self.log, t_ns, self._helpers_realtime())
        if self.reference_path is not None:
            self.log.write("/path/reference", t_ns, fox.poses_in_frame(t_ns, self.reference_path))
        return scheduler

    def _helpers_realtime(self) -> EventRecord:
        """The loop's helper threads (link and GNSS readers, the log writer) at the loop's SCHED_FIFO
        priority too: each takes the GIL now and then, and one preempted by another process while it
        holds the GIL would stall the loop thread behind it for as long (measured: the loop's p99
        wait at 1 kHz on a loaded machine; benchmarks/bench_live_tick.py)."""
        priority = self.cfg.loop.realtime_priority
        done: list[str] = []
        refused: list[str] = []
        for t in threading.enumerate():
            if t is threading.current_thread() or not t.native_id:
                continue
            ok, text = request_realtime(priority, t.native_id)
            (done if ok else refused).append(t.name if ok else f"{t.name}: {text}")
        if refused:
            return EventRecord("warning", f"helper threads not real-time: {'; '.join(refused)}")
        return EventRecord("info", f"helper threads SCHED_FIFO priority {priority}: {', '.join(done)}")

    def _read(
        self, link: SessionLink, gnss: GnssPort | None, pending: list[Received], t: float, dt: float
    ) -> TickInputs:
        """Everything received since the last tick (and the handshake's leftovers), logged, as inputs."""
        received = pending + link.poll()
        chunks = gnss.poll() if gnss is not None else []
        if self._prefetched:
            chunks = self._hand_over(chunks)
        for c in chunks:
            self.log.write_raw("/raw/gnss/rx", self.log_ns(self.session_time(c.t_arrival)), c.data)
        return self.collect(received, chunks, t, dt, handshake_ok=True)

    def _hand_over(self, polled: list[Chunk]) -> list[Chunk]:
        """The GNSS chunks for this tick: those parsed while waiting, then ``polled``, except that a
        chunk not wholly parsed yet and every chunk after it stay for the next waits while the
        oldest of them arrived less than ``idle_parse_hold`` ago (:mod:`orchard_hil.run.gnss_prefetch`)."""
        prefetch = self._prefetch
        assert prefetch is not None and isinstance(self.tick, Tick)  # set up with _prefetched
        chunks, kept = hand_over(
            self._prefetched,
            prefetch.parsed,
            polled,
            self.cfg.gnss.idle_parse_hold,
            time.monotonic(),
            self.tick.gnss_held,
        )
        self._prefetched = kept
        if kept:
            self._held_ticks += 1
            for c in polled:  # kept after the held ones, in order: parsed in the next waits
                prefetch.add(c.data, self.session_time(c.t_arrival))
        return chunks

    def _idle(self, gnss: GnssPort, deadline: float) -> None:
        """Before the tick due at ``deadline`` [s, monotonic]: take each GNSS chunk as it arrives and
        parse it a line at a time (:class:`GnssPrefetch`) while more than ``idle_parse_margin`` is
        left, waiting for one meanwhile (asleep until the loop's spin, then polling). Nothing while
        the tick holds GNSS data back (the chunks after it must be parsed after it)."""
        prefetch = self._prefetch
        assert prefetch is not None and isinstance(self.tick, Tick)  # set up with the schedule in run()
        margin, spin = self.cfg.gnss.idle_parse_margin, self.cfg.loop.spin
        while True:
            left = deadline - time.monotonic()
            if left <= margin or self.tick.gnss_held:
                return
            if prefetch.step():
                continue
            if not gnss.wait(max(0.0, left - spin)):
                if left > spin:
                    continue  # woke at the spin: poll from here on
                while not gnss.ready and deadline - time.monotonic() > margin:
                    pass  # the loop's spin, watching for a chunk
                if not gnss.ready:
                    return
            for c in gnss.poll():
                self._prefetched.append(c)
                prefetch.add(c.data, self.session_time(c.t_arrival))

    def _send(self, link: SessionLink, control: ControlAction | None, v: float, w: float, t: float) -> None:
        """The control message first (if any), then the drive command; a failed send is logged."""
        try:
            if control is not None:
                link.send(Control(control))
            link.send(DriveCommand(v, w))
        except Exception as err:  # a vanished port: the supervisor sees the telemetry stop
            write_record(self.log, self.log_ns(t), EventRecord("error", f"send failed: {err}"))

    def _log_tick(self, inputs: TickInputs, out: TickOutput, t: float, t_ns: int, state: _LoopState) -> None:
        """The tick's inputs (for re-runs), its records, the fixes it parsed and the pose."""
        write_tick_inputs(self.log, inputs, t_ns)
        write_tick_output(self.log, out, t_ns, self.log_ns)
        if out.tracking is not None and out.state in (State.TRACKING, State.DEGRADED):
            self.tracking.add(t, out.tracking)
        est = out.estimate
        if est.ready:
            driven = state.driven
            if not driven or math.hypot(est.x - driven[-1][0], est.y - driven[-1][1]) > DRIVEN_PATH_SPACING:
                driven.append((est.x, est.y, est.theta))

    def _announce(self, t: float, transition: Transition | None) -> None:
        """A supervisor transition on the console (and how to leave FAULT when waiting)."""
        if transition is None:
            return
        tr = transition
        self.console.event(f"[{t:7.2f} s] {tr.previous.value} -> {tr.state.value}: {tr.reason}")
        if tr.state is State.FAULT and self.on_fault == "wait":
            self.console.event("FAULT: the robot is stopped. Press r then Enter to resume, Ctrl-C to quit.")

    def _log_periodic(self, link: SessionLink, t: float, t_ns: int, state: _LoopState) -> None:
        """The link counters and the recent driven path, every :data:`PERIODIC_INTERVAL`."""
        if t >= state.next_counters:
            self.log.write("/link/counters", t_ns, counters_dict(link.counters))
            state.next_counters = t + PERIODIC_INTERVAL
        if t >= state.next_path and state.driven:
            self.log.write("/path/driven", t_ns, fox.poses_in_frame(t_ns, state.driven[-DRIVEN_PATH_WINDOW:]))
            state.next_path = t + PERIODIC_INTERVAL

    def _log_timing(self, t_ns: int, timing: TickTiming, compute: float, cpu: float) -> None:
        stats = self.stats
        write_record(
            self.log,
            t_ns,
            LoopTimingRecord(timing.dt, compute, timing.wake_error, stats.overruns, stats.skipped, cpu),
        )

    def _show_status(
        self,
        link: SessionLink,
        t: float,
        timing: TickTiming,
        out: TickOutput,
        v: float,
        w: float,
        state: _LoopState,
    ) -> None:
        """The console status line, every ``loop.status_every`` seconds."""
        if t < state.next_status:
            return
        tr = out.tracking
        counters = link.counters
        self.console.status(
            status_line(
                t=t,
                state=out.state.value,
                rate_hz=1.0 / timing.dt if timing.dt > 0 else math.nan,
                cross_track=tr.cross_track if tr is not None else math.nan,
                heading_error=tr.theta_e if tr is not None else math.nan,
                v=v,
                w=w,
                frames_in=counters.frames_in,
                rejected=sum(counters.rejected.values()),
                skipped=self.stats.skipped,
            )
        )
        state.next_status = t + self.cfg.loop.status_every

    def _check_log(self, background: QueuedSink) -> None:
        """A failing session log stops the robot."""
        if background.error is not None and not self.flags.stop.is_set():
            self.console.event(f"session log failing ({background.error}): stopping the robot")
            self.flags.stop.set()

    def _should_stop(self) -> bool:
        """A second Ctrl-C, or the supervisor finished (unless FAULT waits for the operator)."""
        if self.flags.hard_stop.is_set():
            return True
        sup = self.tick.supervisor
        return sup.finished and not (
            sup.state is State.FAULT and self.on_fault == "wait" and not self.flags.stop.is_set()
        )

    def _finish(self, link: SessionLink, state: _LoopState, scheduler: str) -> RunResult:
        """Leave the chassis at rest and disabled whatever happened, log the rest, and report."""
        for _ in range(3):
            try:
                link.send(DriveCommand(0.0, 0.0))
                link.send(Control(ControlAction.DISABLE))
            except Exception:  # the port may be gone; the chassis watchdog stops it then
                break
        self.drain_raw()
        if self._prefetch is not None:
            p = self._prefetch
            text = (
                f"gnss idle parse: {p.lines_ahead} lines parsed while waiting, {p.chunks_ahead} chunks "
                f"wholly; {p.chunks_in_tick} chunks (or their rest) parsed inside the tick; "
                f"{self._held_ticks} ticks left a chunk to the next wait"
            )
            write_record(
                self.log, self.log_ns(self.session_time(self.clock.now())), EventRecord("info", text)
            )
        if state.driven:
            t_end = self.log_ns(self.session_time(self.clock.now()))
            self.log.write("/path/driven", t_end, fox.poses_in_frame(t_end, state.driven))
        sup = self.tick.supervisor
        return RunResult(
            log_path=Path(self.log.path),
            final_state=sup.state,
            final_reason=sup.reason,
            stats=self.stats.summary(),
            link=counters_dict(link.counters),
            tracking=self.tracking.summary(),
            scheduler=scheduler,
        )


def counters_dict(counters: LinkCounters) -> dict[str, Any]:
    return dataclasses.asdict(counters)


def install_signal_handlers(flags: StopFlags) -> None:
    signal.signal(signal.SIGINT, flags.on_signal)
    signal.signal(signal.SIGTERM, flags.on_signal)


def start_resume_reader(flags: StopFlags, stream: Iterable[str]) -> None:
    """Watch the operator's terminal for ``r`` + Enter (the explicit action that leaves FAULT)."""

    def read() -> None:
        for line in stream:
            if line.strip().lower() == "r":
                flags.resume.set()

    threading.Thread(target=read, name="operator-keys", daemon=True).start()


def open_links(cfg: HostConfig, tap: Callable[[str, float, bytes], None]) -> tuple[Link, GnssPort | None]:
    if not cfg.link.port:
        raise OrchardHilError("no chassis port: give --port or set link.port in the config")
    link = open_link(config=cfg.link, tap=tap)
    gnss = None
    if cfg.gnss.port:
        try:
            gnss = GnssPort(cfg.gnss)
        except Exception:
            link.close()
            raise
    return link, gnss

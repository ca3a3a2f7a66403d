"""The live run: open the links, shake hands, then run the tick at a fixed rate and log everything.

This module is the thin shell around :class:`orchard_hil.run.tick.Tick`: it owns the clock, the
threads (the link's reader, the GNSS reader), the signals and the session log. Nothing here computes
a command; everything it feeds the tick is logged on ``/tick/inputs`` so that a re-run reproduces it.
"""

from __future__ import annotations

import math
import signal
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from orchard_hil.errors import OrchardHilError
from orchard_hil.log import SessionLog
from orchard_hil.log import schemas as fox
from orchard_hil.run.clock import LoopClock, WallClock
from orchard_hil.run.console import Console, status_line
from orchard_hil.run.gnss_port import GnssPort
from orchard_hil.run.rate import LoopStats
from orchard_hil.run.supervisor import State
from orchard_hil.run.tick import GnssChunk, ImuSample, OdometrySample, StatusSample, Tick, TickInputs
from protocols import codec
from protocols.link import Received, open_link
from protocols.messages import Control, ControlAction, DriveCommand, Imu, Status, Version, WheelOdometry

NS = 1_000_000_000


class TrackingStats:
    """Running cross-track / heading figures over the tracking phase (after ``transient`` seconds)."""

    def __init__(self, transient: float = 0.0) -> None:
        self.transient = transient
        self.t_start: float | None = None
        self.n = 0
        self.sum_xte2 = 0.0
        self.max_xte = 0.0
        self.sum_he2 = 0.0
        self.last: dict[str, Any] | None = None

    def add(self, t: float, tracking: dict[str, Any]) -> None:
        if self.t_start is None:
            self.t_start = t
        self.last = tracking
        if t - self.t_start < self.transient:
            return
        xte, he = tracking["cross_track"], tracking["theta_e"]
        self.n += 1
        self.sum_xte2 += xte * xte
        self.max_xte = max(self.max_xte, abs(xte))
        self.sum_he2 += he * he

    def summary(self) -> dict[str, float]:
        if self.last is None:
            return {}
        n = max(self.n, 1)
        return {
            "cross-track RMS [m]": math.sqrt(self.sum_xte2 / n) if self.n else math.nan,
            "cross-track max [m]": self.max_xte if self.n else math.nan,
            "heading error RMS [rad]": math.sqrt(self.sum_he2 / n) if self.n else math.nan,
            "final position error [m]": math.hypot(self.last["x_e"], self.last["y_e"]),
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

    def on_signal(self, signum: int, frame: Any) -> None:
        if self.stop.is_set():
            self.hard_stop.set()  # a second Ctrl-C: zero at once
        self.stop.set()


def handshake(
    link: Any, timeout: float, now: Callable[[], float] = time.monotonic
) -> tuple[Version, list[Received]]:
    """Ask the chassis for its Version and check its fingerprint against ours.

    Returns the Version and the other messages received meanwhile (the first tick gets them).
    Raises LinkError if the chassis does not answer, FingerprintMismatch if it speaks another spec.
    """
    from protocols.errors import LinkError

    pending: list[Received] = []
    deadline = now() + timeout
    next_request = 0.0
    while True:
        t = now()
        if t >= deadline:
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


class RunSession:
    """One session against one chassis. ``run()`` returns when the supervisor has stopped the robot."""

    def __init__(
        self,
        *,
        config: Any,
        tick: Tick,
        log: SessionLog,
        console: Console,
        flags: StopFlags | None = None,
        on_fault: str = "exit",
        reference_path: Any = None,
        t0: float | None = None,
        t0_unix_ns: int | None = None,
        clock: LoopClock | None = None,
    ) -> None:
        self.cfg = config
        self.tick = tick
        self.log = log
        self.console = console
        self.flags = flags or StopFlags()
        self.on_fault = on_fault
        self.reference_path = reference_path
        self._raw: deque[tuple[str, float, bytes]] = deque()
        self.stats = LoopStats()
        self.tracking = TrackingStats(config.check.transient)
        self.clock: LoopClock = clock or WallClock()
        self.t0 = self.clock.now() if t0 is None else t0  # [s] session time 0, monotonic clock
        self.t0_unix_ns = time.time_ns() if t0_unix_ns is None else t0_unix_ns  # log time of session time 0

    # -- time ---------------------------------------------------------------------------------------
    def session_time(self, mono: float) -> float:
        return mono - self.t0

    def log_ns(self, t_session: float) -> int:
        return self.t0_unix_ns + int(round(t_session * NS))

    def tap(self, direction: str, t: float, data: bytes) -> None:
        """Called by the link's threads for every raw chunk; logged by the loop thread."""
        self._raw.append((direction, t, bytes(data)))

    # -- one tick's inputs --------------------------------------------------------------------------
    def collect(
        self, received: list[Received], chunks: list[Any], t: float, dt: float, handshake_ok: bool
    ) -> TickInputs:
        odo, imu, status = [], [], []
        for r in received:
            ts = self.session_time(r.t_arrival)
            m = r.message
            if isinstance(m, WheelOdometry):
                odo.append(OdometrySample(ts, m.v_left, m.v_right))
                self.log.write(
                    "/chassis/odometry",
                    self.log_ns(ts),
                    {
                        "v_left": m.v_left,
                        "v_right": m.v_right,
                        "counter": r.counter,
                        "verdict": r.verdict.name,
                    },
                )
            elif isinstance(m, Imu):
                imu.append(ImuSample(ts, m.yaw_rate, m.accel_x, m.accel_y))
                self.log.write(
                    "/chassis/imu",
                    self.log_ns(ts),
                    {"yaw_rate": m.yaw_rate, "accel_x": m.accel_x, "accel_y": m.accel_y},
                )
            elif isinstance(m, Status):
                status.append(
                    StatusSample(ts, int(m.mode), int(m.faults), m.battery_voltage, m.last_command_counter)
                )
                self.log.write(
                    "/chassis/status",
                    self.log_ns(ts),
                    {
                        "mode": m.mode.name,
                        "faults": int(m.faults),
                        "battery_voltage": m.battery_voltage,
                        "last_command_counter": m.last_command_counter,
                    },
                )
            elif isinstance(m, Version):
                self.log.write(
                    "/events",
                    self.log_ns(ts),
                    {
                        "level": "warning",
                        "text": (
                            f"chassis sent Version {m.major}.{m.minor} fingerprint "
                            f"{m.fingerprint:#010x} mid-run"
                        ),
                    },
                )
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
        )

    def _take_resume(self) -> bool:
        if self.flags.resume.is_set():
            self.flags.resume.clear()
            return True
        return False

    def drain_raw(self) -> None:
        while self._raw:
            direction, t, data = self._raw.popleft()
            topic = "/raw/chassis/rx" if direction == "rx" else "/raw/chassis/tx"
            self.log.write_raw(topic, self.log_ns(self.session_time(t)), data)

    # -- the loop -----------------------------------------------------------------------------------
    def run(
        self, link: Any, gnss: GnssPort | None, pending: list[Received], background: Any = None
    ) -> RunResult:
        """Track until the supervisor has stopped the robot. ``background``: the BackgroundLog
        behind ``self.log`` (kicked after each tick; a write error there stops the robot)."""
        cfg = self.cfg
        period = 1.0 / cfg.loop.rate_hz
        scheduler = self.clock.request_realtime(cfg.loop.realtime_priority)
        self.log.write(
            "/events",
            self.log_ns(0.0),
            {
                "level": "info" if "FIFO" in scheduler and "not" not in scheduler else "warning",
                "text": f"scheduler: {scheduler}",
            },
        )
        if self.reference_path is not None:
            self.log.write(
                "/path/reference", self.log_ns(0.0), fox.poses_in_frame(self.log_ns(0.0), self.reference_path)
            )
        sched = self.clock.schedule(period, cfg.loop.spin)
        driven: list[tuple[float, float, float]] = []
        next_status = 0.0
        next_counters = 0.0
        next_path = 1.0
        while True:
            timing = sched.wait()
            c0 = time.perf_counter()
            t = self.session_time(timing.woke)
            received = pending + link.poll()
            pending = []
            chunks = gnss.poll() if gnss is not None else []
            for c in chunks:
                self.log.write_raw("/raw/gnss/rx", self.log_ns(self.session_time(c.t_arrival)), c.data)
            inputs = self.collect(received, chunks, t, timing.dt, handshake_ok=True)
            out = self.tick.step(inputs)
            if self.flags.hard_stop.is_set():
                out_v, out_w = 0.0, 0.0
            else:
                out_v, out_w = out.v, out.w
            try:
                if out.control is not None:
                    link.send(Control(out.control))
                link.send(DriveCommand(out_v, out_w))
            except Exception as err:  # a vanished port: the supervisor sees the telemetry stop
                self.log.write("/events", self.log_ns(t), {"level": "error", "text": f"send failed: {err}"})
            t_ns = self.log_ns(t)
            self.log.write("/tick/inputs", t_ns, inputs.to_json())
            for topic, payload in out.records:
                self.log.write(topic, t_ns, payload)
                if topic == "/control/tracking" and out.state in (State.TRACKING, State.DEGRADED):
                    self.tracking.add(t, payload)
            for fix in out.fixes:
                fix_ns = self.log_ns(fix.t)
                self.log.write(
                    "/gnss/fix",
                    fix_ns,
                    fox.location_fix(
                        fix_ns,
                        fix.lat,
                        fix.lon,
                        fix.alt if math.isfinite(fix.alt) else 0.0,
                        fix.sigma_east,
                        fix.sigma_north,
                    ),
                )
            est = out.estimate
            if est.ready:
                self.log.write("/pose", t_ns, fox.pose_in_frame(t_ns, est.x, est.y, est.theta))
                self.log.write("/tf", t_ns, fox.frame_transform(t_ns, est.x, est.y, est.theta))
                if not driven or math.hypot(est.x - driven[-1][0], est.y - driven[-1][1]) > 0.05:
                    driven.append((est.x, est.y, est.theta))
            if out.transition is not None:
                tr = out.transition
                self.console.event(f"[{t:7.2f} s] {tr.previous.value} -> {tr.state.value}: {tr.reason}")
                if tr.state is State.FAULT and self.on_fault == "wait":
                    self.console.event(
                        "FAULT: the robot is stopped. Press r then Enter to resume, Ctrl-C to quit."
                    )
            self.drain_raw()
            if t >= next_counters:
                self.log.write("/link/counters", t_ns, counters_dict(link.counters))
                next_counters = t + 1.0
            if t >= next_path and driven:
                self.log.write("/path/driven", t_ns, fox.poses_in_frame(t_ns, driven[-600:]))
                next_path = t + 1.0
            compute = time.perf_counter() - c0
            self.stats.record(timing, compute, period)
            self.log.write(
                "/loop/timing",
                t_ns,
                {
                    "period": timing.dt,
                    "compute": compute,
                    "wake_error": timing.wake_error,
                    "overruns": self.stats.overruns,
                    "skipped": self.stats.skipped,
                },
            )
            if t >= next_status:
                xte = _cross_track(out.records)
                counters = link.counters
                self.console.status(
                    status_line(
                        t=t,
                        state=out.state.value,
                        rate_hz=1.0 / timing.dt if timing.dt > 0 else math.nan,
                        cross_track=xte[0],
                        heading_error=xte[1],
                        v=out_v,
                        w=out_w,
                        frames_in=counters.frames_in,
                        rejected=sum(counters.rejected.values()),
                        skipped=self.stats.skipped,
                    )
                )
                next_status = t + cfg.loop.status_every
            if background is not None:
                background.kick()
                if background.error is not None and not self.flags.stop.is_set():
                    self.console.event(f"session log failing ({background.error}): stopping the robot")
                    self.flags.stop.set()
            sup = self.tick.supervisor
            if self.flags.hard_stop.is_set():
                break
            if sup.finished and not (
                sup.state is State.FAULT and self.on_fault == "wait" and not self.flags.stop.is_set()
            ):
                break
        # Leave the chassis at rest and disabled whatever happened above.
        for _ in range(3):
            try:
                link.send(DriveCommand(0.0, 0.0))
                link.send(Control(ControlAction.DISABLE))
            except Exception:  # the port may be gone; the chassis watchdog stops it then
                break
        self.drain_raw()
        if driven:
            t_end = self.log_ns(self.session_time(self.clock.now()))
            self.log.write("/path/driven", t_end, fox.poses_in_frame(t_end, driven))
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


def _cross_track(records: list[tuple[str, dict[str, Any]]]) -> tuple[float, float]:
    for topic, payload in records:
        if topic == "/control/tracking":
            return payload.get("cross_track", math.nan), payload.get("theta_e", math.nan)
    return math.nan, math.nan


def counters_dict(counters: Any) -> dict[str, Any]:
    import dataclasses

    if dataclasses.is_dataclass(counters) and not isinstance(counters, type):
        return dataclasses.asdict(counters)
    return dict(vars(counters))


def install_signal_handlers(flags: StopFlags) -> None:
    signal.signal(signal.SIGINT, flags.on_signal)
    signal.signal(signal.SIGTERM, flags.on_signal)


def start_resume_reader(flags: StopFlags, stream: Any) -> None:
    """Watch the operator's terminal for ``r`` + Enter (the explicit action that leaves FAULT)."""

    def read() -> None:
        for line in stream:
            if line.strip().lower() == "r":
                flags.resume.set()

    threading.Thread(target=read, name="operator-keys", daemon=True).start()


def open_links(cfg: Any, tap: Callable[[str, float, bytes], None]) -> tuple[Any, GnssPort | None]:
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

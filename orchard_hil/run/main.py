"""Wiring for ``orchard-hil run``: config -> pure parts -> links -> session -> summary and exit code.

:func:`build_tick` is also what ``orchard-hil replay --rerun`` uses, so a re-run builds exactly the
tick the live run had.
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import gc
import json
import sys
import time
from pathlib import Path
from typing import Any

from orchard_hil.config import HostConfig
from orchard_hil.control import make_controller
from orchard_hil.estimation import GnssInput
from orchard_hil.log import SessionLog
from orchard_hil.log.background import BackgroundLog
from orchard_hil.log.metadata import session_metadata
from orchard_hil.log.process import LogServer, ProcessLog
from orchard_hil.log.sink import LogSink
from orchard_hil.run.console import Console
from orchard_hil.run.paths import make_dirs
from orchard_hil.run.session import (
    RawCapture,
    RunResult,
    RunSession,
    StopFlags,
    handshake,
    install_signal_handlers,
    open_links,
    start_resume_reader,
)
from orchard_hil.run.supervisor import State, Supervisor
from orchard_hil.run.tick import Tick
from orchard_hil.trajectory import Trajectory, make_trajectory
from protocols.messages import Version


def build_tick(cfg: HostConfig, base_dir: Path | None = None) -> tuple[Tick, Trajectory]:
    """The deterministic tick for ``cfg`` and its trajectory (for the reference path).

    A lat/lon waypoint file is mapped into the estimator's ENU frame when the estimator's datum is
    configured and the waypoints name none, so the reference and the pose share one frame.
    """
    traj_cfg = cfg.trajectory
    datum = cfg.estimator.datum
    if traj_cfg.kind == "waypoints" and traj_cfg.waypoints.datum is None and datum.mode == "config":
        assert datum.lat is not None and datum.lon is not None  # DatumConfig requires them in this mode
        traj_cfg = dataclasses.replace(
            traj_cfg,
            waypoints=dataclasses.replace(traj_cfg.waypoints, datum=(datum.lat, datum.lon, datum.alt)),
        )
    trajectory = make_trajectory(traj_cfg, base_dir)
    # the EKF imported only here (filterpy imports scipy.stats: a second of CPU): what imports this
    # module to refuse bad input first (``replay --rerun`` of a session without tick inputs) does not
    # pay for it
    from orchard_hil.estimation.estimator import PoseEstimator

    path = trajectory.path_points(cfg.controller.pure_pursuit.path_step)
    controller = make_controller(cfg.controller, path)
    tick = Tick(
        estimator=PoseEstimator(cfg.estimator),
        gnss_input=GnssInput(cfg.estimator.gnss),
        controller=controller,
        trajectory=trajectory,
        supervisor=Supervisor(cfg.supervisor),
        limits=cfg.limits,
        enable_retry=cfg.loop.enable_retry,
        delay=cfg.controller.delay,
    )
    return tick, trajectory


def freeze_heap() -> None:
    """Move every object alive now out of the cyclic garbage collector's reach (``gc.freeze``).

    The imported modules, the tick and its filters are ~80 000 tracked objects: a full collection
    walks them all, measured 80-260 ms on the loop thread (``gc.collect()`` after ``build_tick``
    on the shared 2-core machine), a burst of overruns at any rate and a chassis watchdog trip
    when it comes after a fork, since the walk writes to every object's header and so copies
    every page the log's writer process shares. Frozen, a full collection walks only what the
    session allocated since (measured ~0.003 ms right after). Nothing frozen is ever freed:
    the price is what is alive at the start of a session, kept for its length.
    """
    gc.freeze()


def default_log_path(cfg: HostConfig, now: _dt.datetime | None = None) -> Path:
    if cfg.log.path:
        return Path(cfg.log.path)
    now = now or _dt.datetime.now(_dt.UTC)
    return Path(cfg.log.dir) / (now.strftime("%Y%m%dT%H%M%S.%fZ") + ".mcap")


def summary_rows(result: RunResult, tracking: dict[str, float]) -> list[tuple[str, Any]]:
    s = result.stats
    link = result.link
    rows: list[tuple[str, Any]] = [
        ("end state", f"{result.final_state.value} ({result.final_reason})"),
        ("log", str(result.log_path)),
        ("scheduler", result.scheduler),
        ("ticks", s["ticks"]),
        ("skipped ticks", s["skipped"]),
        ("overruns", s["overruns"]),
        ("mean period error [ms]", s["mean_period_error"] * 1e3),
        ("wake error p50/p99 [ms]", f"{s['wake_error_p50'] * 1e3:.3f} / {s['wake_error_p99'] * 1e3:.3f}"),
        ("tick compute p50/p99 [us]", f"{s['compute_p50'] * 1e6:.0f} / {s['compute_p99'] * 1e6:.0f}"),
        ("frames in/out", f"{link.get('frames_in', 0)} / {link.get('frames_out', 0)}"),
        ("frames rejected", sum(link.get("rejected", {}).values())),
        ("E2E verdicts", ", ".join(f"{k}={v}" for k, v in sorted(link.get("e2e", {}).items())) or "none"),
    ]
    for key, value in tracking.items():
        rows.append((key, value))
    return rows


def session_metadata_records(
    resolved: dict[str, Any],
    *,
    command: str,
    started_utc: str,
    t0_mono_ns: int,
    t0_unix_ns: int,
    port: str,
    gnss_port: str,
    version: Version,
) -> dict[str, dict[str, str]]:
    """The metadata records of a session log: what produced it, the resolved config, the clock and
    the chassis (also what the closed-loop runner of ``orchard_hil.twin`` writes, on its clock)."""
    metadata = session_metadata(resolved, command=command, started_utc=started_utc)
    metadata["clock"] = {
        "monotonic_t0_ns": str(t0_mono_ns),
        "unix_t0_ns": str(t0_unix_ns),
        "note": "log time = unix_t0_ns + session time; session time = monotonic - monotonic_t0",
    }
    metadata["chassis"] = {
        "port": port,
        "gnss": gnss_port,
        "protocol": f"{version.major}.{version.minor}",
        "fingerprint": f"{version.fingerprint:#010x}",
    }
    return metadata


def run_config(
    cfg: HostConfig,
    resolved: dict[str, Any],
    base_dir: Path | None,
    *,
    on_fault: str = "exit",
    live: bool = False,
    live_host: str = "127.0.0.1",
    live_port: int = 8765,
    as_json: bool = False,
    quiet: bool = False,
) -> int:
    """Run one session of a loaded config (``resolved`` is what the log stores of it; ``base_dir``
    where its relative paths start); returns the process exit code (0: stopped normally, 1: ended
    in FAULT)."""
    tick, trajectory = build_tick(cfg, base_dir)
    console = Console(quiet=quiet)
    flags = StopFlags()
    install_signal_handlers(flags)
    freeze_heap()
    # the log's writer process is forked first, before any thread exists (orchard_hil.log.process)
    server = LogServer.start() if cfg.log.writer == "process" else None
    try:
        result = _run_session(
            cfg,
            resolved,
            tick,
            trajectory,
            console,
            flags,
            on_fault=on_fault,
            live=live,
            live_host=live_host,
            live_port=live_port,
            server=server,
        )
    finally:
        if server is not None:
            server.close()
    tracking = result.tracking
    delay = tick.delay_summary()  # command round trip and actuator response (docs/CONTROL_LAW.md section 18)
    rows = summary_rows(result, tracking) + list(delay.items())
    if as_json:
        print(
            json.dumps(
                {
                    "end_state": result.final_state.value,
                    "reason": result.final_reason,
                    "log": str(result.log_path),
                    "loop": result.stats,
                    "link": result.link,
                    "tracking": tracking,
                    "delay": delay,
                    "scheduler": result.scheduler,
                },
                default=str,
            )
        )
    else:
        console.summary(rows)
    return 0 if result.final_state is State.STOPPED else 1


def _open_log(
    cfg: HostConfig, path: Path, metadata: dict[str, dict[str, str]], server: LogServer | None
) -> ProcessLog | BackgroundLog:
    """The session log as ``[log] writer`` says: written by ``server``'s process, or by a thread."""
    if server is not None:
        return ProcessLog(server, path, metadata=metadata, flush_interval=cfg.log.flush_interval)
    return BackgroundLog(SessionLog(path, metadata=metadata, flush_interval=cfg.log.flush_interval))


def _run_session(
    cfg: HostConfig,
    resolved: dict[str, Any],
    tick: Tick,
    trajectory: Trajectory,
    console: Console,
    flags: StopFlags,
    *,
    on_fault: str,
    live: bool,
    live_host: str,
    live_port: int,
    server: LogServer | None,
) -> RunResult:
    """Open the links, shake hands, open the session log and run the session on it."""
    log_path = default_log_path(cfg)
    raw = RawCapture()  # the link's raw-bytes hook; the session logs what it captures
    link, gnss = open_links(cfg, raw)
    try:
        version, pending = handshake(link, cfg.supervisor.version_timeout)
        from protocols.codec import FINGERPRINT  # built by the handshake already

        console.event(
            f"chassis on {cfg.link.port}: protocol {version.major}.{version.minor}, "
            f"fingerprint {version.fingerprint:#010x} "
            + (
                "(matches)"
                if version.fingerprint == FINGERPRINT
                else "(the previous minor version: accepted, its Status carries no command age)"
            )
        )
        t0_mono_ns, t0_unix_ns = time.monotonic_ns(), time.time_ns()
        metadata = session_metadata_records(
            resolved,
            command="run " + " ".join(sys.argv[2:]),
            started_utc=_dt.datetime.now(_dt.UTC).isoformat(),
            t0_mono_ns=t0_mono_ns,
            t0_unix_ns=t0_unix_ns,
            port=cfg.link.port,
            gnss_port=cfg.gnss.port,
            version=version,
        )
        make_dirs(log_path.parent)  # only now: a refused start leaves nothing behind
        with _open_log(cfg, log_path, metadata, server) as background:
            writer: LogSink = background
            live_sink = None
            if live:
                from orchard_hil.run.live import LiveTee

                live_sink = LiveTee(background, host=live_host, port=live_port)
                writer = live_sink
                console.event(f"live: Foxglove WebSocket on {live_sink.url}")
            points = trajectory.path_points(0.1)
            session = RunSession(
                config=cfg,
                tick=tick,
                log=writer,
                console=console,
                flags=flags,
                on_fault=on_fault,
                reference_path=[(float(x), float(y), 0.0) for x, y in points],
                raw=raw,
                t0=t0_mono_ns / 1e9,
                t0_unix_ns=t0_unix_ns,
            )
            if on_fault == "wait" and sys.stdin is not None and sys.stdin.isatty():
                start_resume_reader(flags, sys.stdin)
            freeze_heap()  # what the links, the handshake and the log's start made
            try:
                result = session.run(link, gnss, pending, background=background)
            finally:
                if live_sink is not None:
                    live_sink.close_server()
                    result_live = live_sink.stats.as_dict()
                    console.event(f"live: {result_live}")
        if background.dropped or background.error is not None:
            console.event(f"session log: {background.dropped} messages dropped, error: {background.error}")
    finally:
        link.close()
        if gnss is not None:
            gnss.close()
    return result

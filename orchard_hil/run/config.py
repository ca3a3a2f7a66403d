"""The run's own config tables: ``[loop]``, ``[log]`` and ``[check]``.

The full host config (:class:`orchard_hil.config.HostConfig`) composes these with the link, GNSS,
controller, trajectory, estimator, supervisor and limits tables.
"""

from __future__ import annotations

from dataclasses import dataclass

from protocols.configfile import closed_interval, non_negative, positive, spec


@dataclass(frozen=True)
class LoopConfig:
    """``[loop]``: the fixed-rate control loop."""

    rate_hz: float = closed_interval(20.0, 1000.0, "Hz", 100.0, "control loop rate")
    spin: float = spec(
        0.0005,
        unit="s",
        check=lambda s: 0 <= s < 0.01,
        rule="in [0, 0.01)",
        doc="busy-wait this long before each deadline",
    )
    realtime_priority: int = spec(
        10, check=lambda p: 0 <= p <= 99, rule="in [0, 99]", doc="SCHED_FIFO priority when permitted; 0: off"
    )
    enable_retry: float = positive("s", 0.25, "resend ENABLE this often while waiting for the chassis")
    status_every: float = positive("s", 0.25, "console status line refresh period")


@dataclass(frozen=True)
class LogConfig:
    """``[log]``: the MCAP session log."""

    dir: str = spec("logs", doc="directory for session logs (file name: <UTC time>.mcap)")
    path: str = spec("", doc="exact log path (overrides dir)")
    flush_interval: float = positive("s", 1.0, "close an MCAP chunk at least this often")
    writer: str = spec(
        "process",
        check=lambda w: w in ("process", "thread"),
        rule="process or thread",
        doc="who writes the MCAP file: a forked process fed through a pipe, or a thread of the host",
    )


@dataclass(frozen=True)
class CheckConfig:
    """``[check]``: pass/fail bounds for ``orchard-hil emulate --check``."""

    max_cross_track_rms: float = positive("m", 0.1, "cross-track RMS error while tracking")
    max_final_position_error: float = positive("m", 0.2, "position error at the end of the trajectory")
    max_heading_rms: float = positive("rad", 0.2, "heading error RMS while tracking")
    max_skipped_ratio: float = spec(
        0.05, check=lambda x: 0 <= x <= 1, rule="in [0, 1]", doc="skipped ticks / ticks"
    )
    allow_fault: bool = spec(False, doc="a FAULT end state passes the check")
    transient: float = non_negative("s", 3.0, "ignore this initial period when computing the RMS figures")

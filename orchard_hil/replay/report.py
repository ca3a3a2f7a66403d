"""The report on one session: what happened, how well it tracked, how the loop and links behaved.

:func:`report_session` computes a :class:`SessionReport` from a :class:`~orchard_hil.log.Session`
(one streaming pass, :func:`orchard_hil.replay.channels.collect`); tracking indices come from
:func:`orchard_hil.metrics.tracking_metrics` (docs/CONTROL_LAW.md section 10) over the ticks that logged
``/control/tracking``, with the commands and sliding variables of the same ticks.
:func:`format_report` prints it for a person, :func:`report_json` gives the same as plain values
for ``--json``. :func:`metric_values` flattens the figures that a change of gains moves, so
:func:`format_comparison` can print two sessions (a log and its re-run) side by side.
"""

from __future__ import annotations

import inspect
import math
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from orchard_hil.log import Session
from orchard_hil.log.records import (
    CommandRecord,
    EstimateQualityRecord,
    LoopTimingRecord,
    SlidingRecord,
    TrackingRecord,
)
from orchard_hil.metrics import project_onto_path, tracking_metrics
from orchard_hil.replay.channels import Channels, Series, collect
from orchard_hil.run.config import CheckConfig
from orchard_hil.run.roundtrip import fit_actuator_response, wheel_commands

#: keyword options of tracking_metrics (``transient`` arrived later than the others)
_METRIC_OPTIONS = frozenset(inspect.signature(tracking_metrics).parameters)
POSITION_TOLERANCE = 0.01  # [m] settling band (docs/CONTROL_LAW.md section 10)
HEADING_TOLERANCE = 0.01  # [rad]


@dataclass(frozen=True)
class LoopFigures:
    """Fixed-rate loop statistics from ``/loop/timing``: periods, wake errors, compute [s]."""

    ticks: int
    rate_hz: float
    nominal_period: float
    nominal_from: str  # "config" or "median period"
    period_error_p50: float  # |period - nominal| [s]
    period_error_p99: float
    wake_error_p50: float
    wake_error_p99: float
    compute_p50: float
    compute_p99: float
    overruns: int
    skipped: int


@dataclass(frozen=True)
class LinkFigures:
    """The chassis link's last counters snapshot, and the E2E verdicts of the logged odometry."""

    frames_in: int
    frames_out: int
    bytes_in: int
    bytes_out: int
    crc_errors: int
    lost: int
    rejected: dict[str, int]
    e2e: dict[str, int]
    odometry_verdicts: dict[str, int]
    tx_dropped: dict[str, int] = field(default_factory=dict)
    rx_overflow: int = 0
    disconnects: int = 0
    reconnects: int = 0


@dataclass(frozen=True)
class EstimatorFigures:
    """From ``/estimate/quality``: readiness, staleness (ticks per sensor), rejections, sigmas."""

    ticks: int
    not_ready_ticks: int
    stale_ticks: dict[str, int]
    rejections: dict[str, int]
    sigma_xy_p50: float
    sigma_xy_max: float
    sigma_theta_max: float


@dataclass(frozen=True)
class TrackingFigures:
    """docs/CONTROL_LAW.md section 10 indices over the tracked ticks, plus RMS of the errors."""

    samples: int
    duration: float  # [s] from the first to the last tracked tick
    metrics: dict[str, float | None]  # orchard_hil.metrics.TrackingMetrics as a dict
    heading_error_rms: float  # [rad]
    position_error_rms: float  # [m] of sqrt(x_e^2 + y_e^2)
    final_position_error: float  # [m]
    # [m] the (estimated) pose's distance to the reference path, geometric, after ``transient`` [s]
    # (what emulate --check bounds for the true pose); None when tracking was no longer than that
    cross_track_rms: float | None = None
    cross_track_max: float | None = None
    transient: float = 0.0


@dataclass(frozen=True)
class DelayFigures:
    """The command round trip (``/link/round_trip``, docs/CONTROL_LAW.md section 18 Eq. D14) over the whole
    session and its last window, the prediction horizon (``/control/delay``) and the actuator
    response fitted to commanded against measured wheel speeds (Eq. D15, D16). Times in [s]."""

    samples: int
    round_trip_p50: float
    round_trip_p95: float
    window_p50: float  # the host's own median and p95 at the end
    window_p95: float
    unmatched: int
    horizon_p50: float | None  # None: the compensation was off
    dead_time: float | None
    time_constant: float | None
    explained: float | None


@dataclass(frozen=True)
class SessionReport:
    """Everything ``orchard-hil replay`` reports about one session log."""

    path: str
    duration: float  # [s] spanned by the messages
    truncated: bool
    problem: str
    messages: int  # recovered
    bytes_recovered: int
    file_size: int
    bad_chunks: int
    channels: dict[str, int]  # topic -> messages
    transitions: list[tuple[float, str, str]]
    events: list[tuple[float, str, str]]
    faults: list[tuple[float, int, str]]
    loop: LoopFigures | None
    link: LinkFigures | None
    estimator: EstimatorFigures | None
    tracking: TrackingFigures | None
    metadata: dict[str, dict[str, str]] = field(default_factory=dict, repr=False)
    delay: DelayFigures | None = None


def _p(values: np.ndarray, q: float) -> float:
    v = values[np.isfinite(values)]
    return float(np.percentile(v, q)) if len(v) else math.nan


def _config_rate(config: dict[str, Any] | None) -> float | None:
    if not config:
        return None
    for table in (
        config.get("loop"),
        config.get("run", {}).get("loop") if isinstance(config.get("run"), dict) else None,
    ):
        if (
            isinstance(table, dict)
            and isinstance(table.get("rate_hz"), (int, float))
            and table["rate_hz"] > 0
        ):
            return float(table["rate_hz"])
    return None


def loop_figures(timing: Series | None, config_rate_hz: float | None) -> LoopFigures | None:
    """Loop statistics from the ``/loop/timing`` series (None when the session has none)."""
    if timing is None:
        return None
    period = timing["period"]
    finite = period[np.isfinite(period) & (period > 0)]
    if config_rate_hz:
        nominal, source = 1.0 / config_rate_hz, "config"
    else:
        nominal, source = (float(np.median(finite)) if len(finite) else math.nan), "median period"
    span = float(timing.t[-1] - timing.t[0]) if len(timing) > 1 else 0.0
    rate = (len(timing) - 1) / span if span > 0 else math.nan
    last = lambda name: int(timing[name][-1]) if np.isfinite(timing[name][-1]) else 0  # noqa: E731
    return LoopFigures(
        ticks=len(timing),
        rate_hz=rate,
        nominal_period=nominal,
        nominal_from=source,
        period_error_p50=_p(np.abs(period - nominal), 50),
        period_error_p99=_p(np.abs(period - nominal), 99),
        wake_error_p50=_p(timing["wake_error"], 50),
        wake_error_p99=_p(timing["wake_error"], 99),
        compute_p50=_p(timing["compute"], 50),
        compute_p99=_p(timing["compute"], 99),
        overruns=last("overruns"),
        skipped=last("skipped"),
    )


def _int_dict(value: Any) -> dict[str, int]:
    if not isinstance(value, dict):
        return {}
    return {str(k): int(v) for k, v in value.items() if isinstance(v, (int, float)) and math.isfinite(v)}


def link_figures(ch: Channels) -> LinkFigures | None:
    """Link statistics from the last ``/link/counters`` snapshot and the odometry verdicts."""
    c = ch.link_counters
    if c is None and not ch.odometry_verdicts:
        return None
    c = c or {}
    rejected, e2e = _int_dict(c.get("rejected")), _int_dict(c.get("e2e"))
    num = lambda k: int(c[k]) if isinstance(c.get(k), (int, float)) else 0  # noqa: E731
    return LinkFigures(
        frames_in=num("frames_in"),
        frames_out=num("frames_out"),
        bytes_in=num("bytes_in"),
        bytes_out=num("bytes_out"),
        crc_errors=sum(n for k, n in rejected.items() if "crc" in k.lower()),
        lost=sum(n for k, n in e2e.items() if k.lower() == "lost"),
        rejected=rejected,
        e2e=e2e,
        odometry_verdicts=dict(ch.odometry_verdicts),
        tx_dropped=_int_dict(c.get("tx_dropped")),
        rx_overflow=num("rx_overflow"),
        disconnects=num("disconnects"),
        reconnects=num("reconnects"),
    )


def estimator_figures(ch: Channels) -> EstimatorFigures | None:
    q = ch.get(EstimateQualityRecord)
    if q is None:
        return None
    sxy, sth = q["sigma_xy"], q["sigma_theta"]
    return EstimatorFigures(
        ticks=ch.quality_ticks,
        not_ready_ticks=ch.not_ready_ticks,
        stale_ticks=dict(ch.stale_ticks),
        rejections=_int_dict(ch.estimator_rejections),
        sigma_xy_p50=_p(sxy, 50),
        sigma_xy_max=_p(sxy, 100),
        sigma_theta_max=_p(sth, 100),
    )


def _config_value(config: dict[str, Any] | None, path: str, default: float) -> float:
    node: Any = config or {}
    for key in path.split("."):
        node = node.get(key) if isinstance(node, dict) else None
    return float(node) if isinstance(node, (int, float)) else default


def delay_figures(ch: Channels, config: dict[str, Any] | None = None) -> DelayFigures | None:
    rt = ch.get("/link/round_trip")
    if rt is None:
        return None
    horizon = ch.get("/control/delay")
    dead = tau = explained = None
    cmd, odo = ch.get("/control/command"), ch.get("/chassis/odometry")
    if cmd is not None and odo is not None:
        track = _config_value(config, "limits.track_width", 0.6)
        since = odo.t[-1] - _config_value(config, "controller.delay.response_window", 20.0)
        keep_c, keep_o = cmd.t >= since - 0.5, odo.t >= since
        left, right = wheel_commands(cmd["v"][keep_c], cmd["w"][keep_c], track)
        fit = fit_actuator_response(
            cmd.t[keep_c],
            np.stack([left, right], axis=1),
            odo.t[keep_o],
            np.stack([odo["v_left"][keep_o], odo["v_right"][keep_o]], axis=1),
        )
        if fit is not None:
            dead, tau, explained = fit.dead_time, fit.time_constant, fit.explained
    return DelayFigures(
        samples=len(rt),
        round_trip_p50=_p(rt["round_trip"], 50),
        round_trip_p95=_p(rt["round_trip"], 95),
        window_p50=float(rt["median"][-1]),
        window_p95=float(rt["p95"][-1]),
        unmatched=int(rt["unmatched"][-1]) if math.isfinite(rt["unmatched"][-1]) else 0,
        horizon_p50=_p(horizon["horizon"], 50) if horizon is not None else None,
        dead_time=dead,
        time_constant=tau,
        explained=explained,
    )


def _same_ticks(base: Series, other: Series | None, names: tuple[str, ...]) -> dict[str, np.ndarray]:
    """``names`` of ``other`` at the ticks (log times) of ``base``; NaN where ``other`` has none."""
    out = {n: np.full(len(base), math.nan) for n in names}
    if other is None:
        return out
    _, ib, io = np.intersect1d(base.t_ns, other.t_ns, assume_unique=False, return_indices=True)
    for n in names:
        out[n][ib] = other[n][io]
    return out


def _has_surfaces(sliding: dict[str, np.ndarray]) -> bool:
    """Whether the controller had sliding surfaces: one without (pure pursuit) logs s1-s3 as zeros
    or nulls throughout, which no sliding-mode run does past its first tick."""
    s = np.concatenate([sliding[n] for n in ("s1", "s2", "s3")])
    return bool(np.any(np.isfinite(s) & (s != 0.0)))


def metric_settings(config: dict[str, Any] | None) -> dict[str, float]:
    """Settling bands [m, rad, -] and the transient [s] the session was scored with, from its
    config's ``[simulate]`` table, else its ``[check]`` table; docs/CONTROL_LAW.md section 10's bands
    otherwise."""
    found: dict[str, float] = {}
    for name in ("simulate", "check"):
        table = (config or {}).get(name)
        if not isinstance(table, dict):
            continue
        for key in ("position_tolerance", "heading_tolerance", "surface_tolerance", "transient"):
            value = table.get(key)
            if (
                key not in found
                and isinstance(value, (int, float))
                and not isinstance(value, bool)
                and math.isfinite(value)
            ):
                found[key] = float(value)
    settings = {"position_tolerance": POSITION_TOLERANCE, "heading_tolerance": HEADING_TOLERANCE} | found
    return {k: v for k, v in settings.items() if k in _METRIC_OPTIONS}


def tracking_figures(ch: Channels, config: dict[str, Any] | None = None) -> TrackingFigures | None:
    """Tracking indices over the ticks that logged ``/control/tracking`` (None without any)."""
    tr = ch.get(TrackingRecord)
    if tr is None:
        return None
    cmd = _same_ticks(tr, ch.get(CommandRecord), ("v", "w"))
    sl = _same_ticks(tr, ch.get(SlidingRecord), ("s1", "s2", "s3"))
    t = tr.t
    x_e, y_e, th_e = tr["x_e"], tr["y_e"], tr["theta_e"]
    m = tracking_metrics(
        t,
        x_e,
        y_e,
        th_e,
        sl["s1"],
        sl["s2"],
        sl["s3"],
        cmd["v"],
        cmd["w"],
        cross_track=tr["cross_track"],
        surfaces=_has_surfaces(sl),
        **metric_settings(config),
    )
    dist = np.hypot(x_e, y_e)
    metrics = m.as_dict()
    # the lateral error against the reference point of the same instant (time-parametrised), over
    # every tracked tick: a tracking error, not the distance to the path (see cross_track_rms)
    metrics["tracking_error_rms"] = metrics.pop("cross_track_rms", None)
    metrics["tracking_error_max"] = metrics.pop("cross_track_max", None)
    transient = check_transient(config)
    geometric = path_distance(tr["x_d"], tr["y_d"], x_e, y_e, t - t[0] >= transient)
    return TrackingFigures(
        samples=len(tr),
        duration=float(t[-1] - t[0]),
        metrics=metrics,
        heading_error_rms=float(np.sqrt(np.mean(th_e * th_e))),
        position_error_rms=float(np.sqrt(np.mean(dist * dist))),
        final_position_error=float(dist[-1]),
        cross_track_rms=geometric[0],
        cross_track_max=geometric[1],
        transient=transient,
    )


def check_transient(config: dict[str, Any] | None) -> float:
    """``check.transient`` [s] of a session's config (its default when the session has none)."""
    value = ((config or {}).get("check") or {}).get("transient")
    if (
        isinstance(value, (int, float))
        and not isinstance(value, bool)
        and math.isfinite(value)
        and value >= 0
    ):
        return float(value)
    return float(CheckConfig().transient)


def path_distance(
    x_d: np.ndarray, y_d: np.ndarray, x_e: np.ndarray, y_e: np.ndarray, scored: np.ndarray
) -> tuple[float | None, float | None]:
    """(RMS, max) [m] of the distance of the poses ``(x_d + x_e, y_d + y_e)`` to the path the
    reference points ``(x_d, y_d)`` trace (dense: one per tick), over the ``scored`` ticks."""
    ok = scored & np.isfinite(x_d) & np.isfinite(y_d) & np.isfinite(x_e) & np.isfinite(y_e)
    path = np.column_stack((x_d, y_d))[np.isfinite(x_d) & np.isfinite(y_d)]
    if len(path):  # a reference at rest repeats its point: one vertex of it
        path = path[np.concatenate(([True], np.any(np.diff(path, axis=0) != 0.0, axis=1)))]
    if not ok.any() or len(path) < 2:
        return None, None
    d = np.abs(project_onto_path(path, np.column_stack((x_d + x_e, y_d + y_e))[ok])[1])
    return float(np.sqrt(np.mean(d * d))), float(d.max())


def report_session(
    session: Session, *, channels: Channels | None = None, progress: bool = False
) -> SessionReport:
    """The report of ``session`` (pass ``channels`` if already collected, e.g. for plots too)."""
    ch = channels if channels is not None else collect(session, progress=progress)
    return SessionReport(
        path=str(session.path),
        duration=session.duration,
        truncated=session.truncated,
        problem=session.problem,
        messages=session.message_count,
        bytes_recovered=session.bytes_recovered,
        file_size=session.file_size,
        bad_chunks=session.bad_chunks,
        channels={t: c.count for t, c in sorted(session.channels.items())},
        transitions=list(ch.transitions),
        events=list(ch.events),
        faults=list(ch.faults),
        loop=loop_figures(ch.get(LoopTimingRecord), _config_rate(session.config)),
        link=link_figures(ch),
        estimator=estimator_figures(ch),
        tracking=tracking_figures(ch, session.config),
        metadata=session.metadata,
        delay=delay_figures(ch, session.config),
    )


# -- output ----------------------------------------------------------------------------------------


def _clean(value: Any) -> Any:
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    return value


def report_json(report: SessionReport) -> dict[str, Any]:
    """The report as JSON-able values (non-finite numbers as null); transitions etc. as objects."""
    d = asdict(report)
    d["transitions"] = [{"t": t, "state": s, "reason": r} for t, s, r in report.transitions]
    d["events"] = [{"t": t, "level": lv, "text": x} for t, lv, x in report.events]
    d["faults"] = [{"t": t, "bits": b, "names": fault_names(b), "mode": m} for t, b, m in report.faults]
    return _clean(d)


def fault_names(bits: int) -> list[str]:
    """Names of the set chassis fault bits (``protocols.messages.FaultBits``); unknown bits as ``bitN``."""
    from protocols.messages import FaultBits

    names = [str(f.name).lower() for f in FaultBits if f.value and bits & f.value]
    known = 0
    for f in FaultBits:
        known |= f.value
    names += [f"bit{i}" for i in range(32) if bits & ~known & (1 << i)]
    return names


def _fmt(value: float | None, unit: str = "", digits: int = 4, missing: str = "n/a") -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return missing
    return f"{value:.{digits}g}{(' ' + unit) if unit else ''}"


#: tracking metric name -> unit, in report order
TRACKING_UNITS = {
    "iae_position": "m s",
    "ise_position": "m^2 s",
    "itae_position": "m s^2",
    "iae_heading": "rad s",
    "ise_heading": "rad^2 s",
    "itae_heading": "rad s^2",
    "tracking_error_rms": "m",
    "tracking_error_max": "m",
    "cross_track_rms": "m",
    "cross_track_max": "m",
    "heading_error_rms": "rad",
    "position_error_rms": "m",
    "final_position_error": "m",
    "settling_x": "s",
    "settling_y": "s",
    "settling_theta": "s",
    "settling_s1": "s",
    "settling_s2": "s",
    "settling_s3": "s",
    "chatter_v": "m/s^2",
    "chatter_w": "rad/s^2",
    "peak_v": "m/s",
    "peak_w": "rad/s",
}


def metric_values(report: SessionReport) -> dict[str, float | None]:
    """The figures a change of gains moves (tracking indices, command counts), flat, for comparisons."""
    out: dict[str, float | None] = {}
    if report.tracking is not None:
        tr = report.tracking
        vals = dict(
            tr.metrics,
            heading_error_rms=tr.heading_error_rms,
            position_error_rms=tr.position_error_rms,
            final_position_error=tr.final_position_error,
            cross_track_rms=tr.cross_track_rms,
            cross_track_max=tr.cross_track_max,
        )
        out.update({k: vals.get(k) for k in TRACKING_UNITS if k in vals})
        out.update({k: v for k, v in vals.items() if k not in out})
    out["commands"] = float(report.channels.get(CommandRecord.TOPIC.name, 0))
    return out


def _missing(name: str) -> str:
    """How a None figure reads: a settling time that is None means the signal never settled."""
    return "not settled" if name.startswith("settling_") else "n/a"


def format_comparison(
    a: SessionReport, b: SessionReport, labels: tuple[str, str] = ("logged", "re-run")
) -> str:
    """Two reports' metrics side by side, with the difference (b - a) and its relative size."""
    va, vb = metric_values(a), metric_values(b)
    names = list(va) + [k for k in vb if k not in va]
    width = max(len(n) for n in names) + 2
    lines = [f"{'metric':<{width}}{labels[0]:>14}{labels[1]:>14}{'b - a':>14}{'change':>9}"]
    for n in names:
        x, y = va.get(n), vb.get(n)
        unit = TRACKING_UNITS.get(n, "")
        diff = (y - x) if x is not None and y is not None else None
        rel = (
            f"{100 * diff / abs(x):+.1f}%"
            if diff is not None and x not in (None, 0) and math.isfinite(diff)
            else ""
        )
        miss = _missing(n)
        lines.append(
            f"{n:<{width}}{_fmt(x, missing=miss):>14}{_fmt(y, missing=miss):>14}{_fmt(diff):>14}{rel:>9}  "
            f"{unit}"
        )
    return "\n".join(lines)


def format_report(report: SessionReport) -> str:
    """The report as text for a terminal."""
    r = report
    out = [f"session {r.path}"]
    if r.truncated:
        out.append(
            f"  FILE CUT SHORT ({r.problem}): recovered {r.messages} messages "
            f"({r.bytes_recovered} of {r.file_size} bytes in complete records)"
        )
    else:
        out.append(f"  complete file, {r.messages} messages, {r.file_size} bytes")
    if r.bad_chunks:
        out.append(f"  {r.bad_chunks} damaged chunk(s) skipped")
    out.append(f"  duration {r.duration:.3f} s")
    product = r.metadata.get("session", {}).get("product")
    fingerprint = r.metadata.get("protocol", {}).get("fingerprint")
    if product or fingerprint:
        out.append(f"  written by {product or '?'}, protocol fingerprint {fingerprint or '?'}")
    out.append("\nchannels")
    width = max((len(t) for t in r.channels), default=0) + 2
    out += [f"  {t:<{width}}{n:>9}" for t, n in r.channels.items()]
    out.append("\nsupervisor")
    out += [f"  {t:9.3f} s  {s:<10} {why}" for t, s, why in r.transitions] or ["  no transitions logged"]
    if r.events:
        out.append("\nevents")
        out += [f"  {t:9.3f} s  {lv:<8} {text}" for t, lv, text in r.events]
    bad = [(t, b, m) for t, b, m in r.faults if b]
    out.append("\nchassis faults")
    out += [f"  {t:9.3f} s  {', '.join(fault_names(b))} (mode {m})" for t, b, m in bad] or ["  none"]
    if r.loop:
        lp = r.loop
        out.append("\nloop")
        out.append(
            f"  {lp.ticks} ticks at {_fmt(lp.rate_hz, 'Hz')} (nominal period "
            f"{_fmt(lp.nominal_period * 1e3, 'ms')}"
            f" from {lp.nominal_from})"
        )
        out.append(
            f"  period error p50 {_fmt(lp.period_error_p50 * 1e3, 'ms')}, p99 "
            f"{_fmt(lp.period_error_p99 * 1e3, 'ms')}; "
            f"wake error p50 {_fmt(lp.wake_error_p50 * 1e3, 'ms')}, p99 {_fmt(lp.wake_error_p99 * 1e3, 'ms')}"
        )
        out.append(
            f"  compute p50 {_fmt(lp.compute_p50 * 1e6, 'us')}, p99 {_fmt(lp.compute_p99 * 1e6, 'us')}; "
            f"overruns {lp.overruns}, skipped ticks {lp.skipped}"
        )
    if r.link:
        lk = r.link
        out.append("\nlink")
        out.append(
            f"  frames in {lk.frames_in}, out {lk.frames_out}; bytes in {lk.bytes_in}, out {lk.bytes_out}"
        )
        out.append(
            f"  CRC errors {lk.crc_errors}, frames lost (E2E) {lk.lost}, receive overflows {lk.rx_overflow}, "
            f"disconnects {lk.disconnects}, reconnects {lk.reconnects}"
        )
        if lk.tx_dropped:
            out.append("  not sent: " + ", ".join(f"{k} {n}" for k, n in sorted(lk.tx_dropped.items())))
        if lk.rejected:
            out.append("  rejected: " + ", ".join(f"{k} {n}" for k, n in sorted(lk.rejected.items())))
        if lk.e2e:
            out.append("  E2E verdicts: " + ", ".join(f"{k} {n}" for k, n in sorted(lk.e2e.items())))
        if lk.odometry_verdicts:
            out.append(
                "  odometry verdicts: "
                + ", ".join(f"{k} {n}" for k, n in sorted(lk.odometry_verdicts.items()))
            )
    if r.estimator:
        es = r.estimator
        out.append("\nestimator")
        out.append(
            f"  {es.ticks} ticks, not ready in {es.not_ready_ticks}; sigma_xy p50 "
            f"{_fmt(es.sigma_xy_p50, 'm')}, "
            f"max {_fmt(es.sigma_xy_max, 'm')}; sigma_theta max {_fmt(es.sigma_theta_max, 'rad')}"
        )
        out.append(
            "  stale: " + (", ".join(f"{k} {n} ticks" for k, n in sorted(es.stale_ticks.items())) or "never")
        )
        out.append(
            "  rejections: " + (", ".join(f"{k} {n}" for k, n in sorted(es.rejections.items())) or "none")
        )
    if r.delay:
        dl = r.delay
        out.append("\ndelay (docs/CONTROL_LAW.md section 18)")
        out.append(
            f"  command round trip p50 {_fmt(dl.round_trip_p50 * 1e3, 'ms')}, p95 "
            f"{_fmt(dl.round_trip_p95 * 1e3, 'ms')} over {dl.samples} samples (last window p50 "
            f"{_fmt(dl.window_p50 * 1e3, 'ms')}, p95 {_fmt(dl.window_p95 * 1e3, 'ms')}); "
            f"unmatched echoes {dl.unmatched}"
        )
        if dl.horizon_p50 is not None:
            out.append(f"  prediction horizon p50 {_fmt(dl.horizon_p50 * 1e3, 'ms')}")
        else:
            out.append("  prediction off (controller.delay.mode = off)")
        if dl.dead_time is not None and dl.time_constant is not None:
            out.append(
                f"  actuator response: dead time {_fmt(dl.dead_time * 1e3, 'ms')}, time constant "
                f"{_fmt(dl.time_constant * 1e3, 'ms')} (the fit explains {_fmt(dl.explained)} of the "
                "measured wheel speeds' variance)"
            )
    out.append("\ntracking")
    if r.tracking is None:
        out.append("  no /control/tracking messages")
    else:
        out.append(f"  {r.tracking.samples} ticks over {r.tracking.duration:.3f} s")
        notes = {
            "tracking_error_rms": "(to the reference point of each instant, whole session)",
            "cross_track_rms": f"(distance to the path after the {r.tracking.transient:g} s transient)",
        }
        for name, value in metric_values(r).items():
            if name != "commands":
                unit = TRACKING_UNITS.get(name, "")
                note = f"{unit:<7}{notes[name]}" if name in notes else unit
                out.append(f"  {name:<22}{_fmt(value, missing=_missing(name)):>12}  {note}".rstrip())
    return "\n".join(out)

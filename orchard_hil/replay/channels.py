"""One pass over a session log into the arrays and event lists that the report and plots use.

:func:`collect` streams the messages once (JSON decoded) and keeps, per topic, only what replay
needs: numeric columns of the flat channels as float arrays with their log times, the pose from
``/pose``, the supervisor transitions, events, chassis fault changes, and the last link counters
and estimator rejection counts. Times are kept as int ns of the log and as seconds relative to the
session's first message (``t0_ns``).
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from orchard_hil.log import Session
from orchard_hil.log.records import (
    ChassisStatusRecord,
    CommandRecord,
    DelayRecord,
    EstimateQualityRecord,
    EventRecord,
    LoopTimingRecord,
    OdometryRecord,
    Record,
    ReferenceRecord,
    RoundTripRecord,
    SlidingRecord,
    SupervisorStateRecord,
    TrackingRecord,
)
from orchard_hil.log.schemas import quaternion_yaw

#: flat topics -> the numeric fields replay keeps (a record's own fields where it has one)
SERIES_FIELDS: dict[str, tuple[str, ...]] = {
    TrackingRecord.TOPIC.name: TrackingRecord.field_names(),
    CommandRecord.TOPIC.name: CommandRecord.field_names(),
    SlidingRecord.TOPIC.name: SlidingRecord.field_names(),
    LoopTimingRecord.TOPIC.name: LoopTimingRecord.field_names(),
    ReferenceRecord.TOPIC.name: ("x", "y", "theta"),
    "/truth": ("x", "y", "theta"),
    "/gnss/observation": ("x", "y"),
    "/gnss/fix": ("latitude", "longitude", "altitude"),
    EstimateQualityRecord.TOPIC.name: ("sigma_xy", "sigma_theta"),
    RoundTripRecord.TOPIC.name: (
        "round_trip",
        "median",
        "p95",
        "unmatched",
    ),  # docs/CONTROL_LAW.md section 18
    DelayRecord.TOPIC.name: ("horizon",),
    OdometryRecord.TOPIC.name: ("v_left", "v_right"),  # and its E2E verdicts, counted below
}
_SUPERVISOR = SupervisorStateRecord.TOPIC.name
_EVENTS = EventRecord.TOPIC.name
_STATUS = ChassisStatusRecord.TOPIC.name
_ODOMETRY = OdometryRecord.TOPIC.name
_QUALITY = EstimateQualityRecord.TOPIC.name
EVENT_TOPICS = (_SUPERVISOR, _EVENTS, _STATUS, "/link/counters", "/pose")
TOPICS = tuple(SERIES_FIELDS) + EVENT_TOPICS


@dataclass(frozen=True)
class Series:
    """Columns of one topic: ``t_ns`` (int64 log time), ``t`` [s] from the session start, and fields."""

    t_ns: np.ndarray
    t: np.ndarray
    fields: dict[str, np.ndarray]

    def __len__(self) -> int:
        return len(self.t_ns)

    def __getitem__(self, name: str) -> np.ndarray:
        return self.fields[name]


@dataclass(frozen=True)
class Channels:
    """What :func:`collect` keeps of a session (see the module docstring)."""

    t0_ns: int
    series: dict[str, Series]
    transitions: list[tuple[float, str, str]] = field(default_factory=list)  # (t [s], state, reason)
    events: list[tuple[float, str, str]] = field(default_factory=list)  # (t [s], level, text)
    faults: list[tuple[float, int, str]] = field(default_factory=list)  # (t [s], bits, mode) on change
    link_counters: dict[str, Any] | None = None  # the last snapshot
    estimator_rejections: dict[str, int] = field(default_factory=dict)  # the last counts
    stale_ticks: dict[str, int] = field(default_factory=dict)  # ticks each sensor was stale
    quality_ticks: int = 0
    not_ready_ticks: int = 0
    odometry_verdicts: dict[str, int] = field(default_factory=dict)

    def get(self, topic: str | type[Record]) -> Series | None:
        """The columns of ``topic`` (a name, or a record type for its topic); None if it has none."""
        s = self.series.get(topic if isinstance(topic, str) else topic.TOPIC.name)
        return s if s is not None and len(s) else None


def _floats(values: list[Any]) -> np.ndarray:
    try:
        return np.asarray(values, dtype=float)  # None (a non-finite value logged as null) -> nan
    except (TypeError, ValueError):
        return np.asarray([v if isinstance(v, (int, float)) else math.nan for v in values], dtype=float)


def collect(session: Session, *, progress: bool = False) -> Channels:
    """Stream ``session`` once and return its :class:`Channels`."""
    t0 = session.start_ns
    cols: dict[str, tuple[list[int], tuple[str, ...], list[list[Any]]]] = {
        topic: ([], names, [[] for _ in names]) for topic, names in SERIES_FIELDS.items()
    }
    cols["/pose"] = ([], ("x", "y", "theta"), [[], [], []])
    transitions: list[tuple[float, str, str]] = []
    events: list[tuple[float, str, str]] = []
    faults: list[tuple[float, int, str]] = []
    last_faults: int | None = None
    link: dict[str, Any] | None = None
    rejections: dict[str, int] = {}
    stale: Counter[str] = Counter()
    quality = not_ready = 0
    verdicts: Counter[str] = Counter()
    for m in session.iter_messages(TOPICS, progress=progress):
        topic, p = m.topic, m.payload
        if not isinstance(p, dict):
            continue
        col = cols.get(topic)
        if col is not None:
            times, names, lists = col
            if topic == "/pose":
                try:
                    pose = p["pose"]
                    pos = pose["position"]
                    values = (pos["x"], pos["y"], quaternion_yaw(pose["orientation"]))
                except (KeyError, TypeError, ValueError):
                    continue
                times.append(m.t_ns)
                for lst, v in zip(lists, values):
                    lst.append(v)
                continue
            times.append(m.t_ns)
            for name, lst in zip(names, lists):
                lst.append(p.get(name))
            if topic == _QUALITY:
                quality += 1
                if not p.get("ready", True):
                    not_ready += 1
                for sensor in p.get("stale") or ():
                    stale[str(sensor)] += 1
                if isinstance(p.get("rejections"), dict):
                    rejections = p["rejections"]
            elif topic == _ODOMETRY:
                verdicts[str(p.get("verdict", "?"))] += 1
            continue
        t = (m.t_ns - t0) * 1e-9
        # (read tolerantly, key by key: a damaged log still gives its other fields)
        if topic == _SUPERVISOR:
            transitions.append((t, str(p.get("state", "?")), str(p.get("reason", ""))))
        elif topic == _EVENTS:
            events.append((t, str(p.get("level", "info")), str(p.get("text", ""))))
        elif topic == _STATUS:
            bits = p.get("faults")
            bits = int(bits) if isinstance(bits, (int, float)) and math.isfinite(bits) else 0
            if bits != last_faults:
                faults.append((t, bits, str(p.get("mode", "?"))))
                last_faults = bits
        elif topic == "/link/counters":
            link = p
    series = {}
    for topic, (times, names, lists) in cols.items():
        t_ns = np.asarray(times, dtype=np.int64)
        series[topic] = Series(t_ns, (t_ns - t0) * 1e-9, {n: _floats(v) for n, v in zip(names, lists)})
    return Channels(
        t0_ns=t0,
        series=series,
        transitions=transitions,
        events=events,
        faults=faults,
        link_counters=link,
        estimator_rejections=dict(rejections),
        stale_ticks=dict(stale),
        quality_ticks=quality,
        not_ready_ticks=not_ready,
        odometry_verdicts=dict(verdicts),
    )

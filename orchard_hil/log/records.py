"""Typed session-log records: one dataclass per JSON channel the host writes, its topic from the registry.

A record is built where the value is known (the tick, the loop) and turned into its JSON payload only
when a :class:`~orchard_hil.log.sink.LogSink` writes it (:func:`write_record`); a
:class:`~orchard_hil.log.process.ProcessLog` is handed the record's field values only, and its
writer process builds the payload (:data:`BUILDERS`: the same ``payload``). Each class takes its
``TOPIC`` from :data:`orchard_hil.log.topics.TOPICS` by name when this module is imported, so a topic
renamed in the registry fails at import, not silently in a reader. Readers of a log use
:meth:`from_payload` (or :func:`read_records`) and the record's attributes, not dict keys.

Records are plain ``slots`` dataclasses, not frozen (a frozen dataclass's ``__init__`` costs several
times a dict's in the loop); nothing mutates one after it is built. Units are in the topic's schema.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from operator import attrgetter
from typing import TYPE_CHECKING, Any, ClassVar, Protocol, Self, TypeGuard, TypeVar

from orchard_hil.log.schemas import estimate_quality, frame_transform, location_fix, pose_in_frame
from orchard_hil.log.sink import DeferringSink, LogSink, ValuesSink
from orchard_hil.log.topics import Topic, topic
from protocols.messages import COMMAND_AGE_UNKNOWN

if TYPE_CHECKING:
    from orchard_hil.log.reader import Session


class Record(Protocol):
    """What a sink needs of a record: its topic and its JSON payload."""

    TOPIC: ClassVar[Topic]

    def payload(self) -> dict[str, Any]: ...


R = TypeVar("R", bound="FlatRecord")


class FlatRecord:
    """A :class:`Record` whose payload keys are its field names: from_payload and field names."""

    __slots__ = ()
    TOPIC: ClassVar[Topic]

    def payload(self) -> dict[str, Any]:
        raise NotImplementedError  # each record class builds its own

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in dataclasses.fields(cls))  # type: ignore[arg-type]

    @classmethod
    def from_payload(cls, payload: Mapping[str, Any]) -> Self:
        """The record a logged payload holds (a missing key raises KeyError naming it)."""
        return cls(**{name: payload[name] for name in cls.field_names()})


def _sigma(value: Any) -> float:
    """A logged sigma: absent (or null, in older logs) until the estimate is ready, i.e. infinite."""
    return math.inf if value is None else float(value)


@dataclass(slots=True)
class CommandRecord(FlatRecord):
    """The drive command sent: after limits (v, w) and the controller's own output (v_raw, w_raw)."""

    TOPIC: ClassVar[Topic] = topic("/control/command")
    v: float
    w: float
    v_raw: float
    w_raw: float

    def payload(self) -> dict[str, Any]:
        return {"v": self.v, "w": self.w, "v_raw": self.v_raw, "w_raw": self.w_raw}


@dataclass(slots=True)
class EstimateQualityRecord(FlatRecord):
    """The EKF's uncertainty, readiness, stale sensors and gate rejections."""

    TOPIC: ClassVar[Topic] = topic("/estimate/quality")
    sigma_xy: float
    sigma_theta: float
    ready: bool
    stale: tuple[str, ...]
    rejections: Mapping[str, int]

    def payload(self) -> dict[str, Any]:  # a sigma that is not finite is left out (schemas.estimate_quality)
        return estimate_quality(self.sigma_xy, self.sigma_theta, self.ready, self.stale, self.rejections)

    @classmethod
    def from_payload(cls, payload: Mapping[str, Any]) -> Self:
        return cls(
            _sigma(payload.get("sigma_xy")),
            _sigma(payload.get("sigma_theta")),
            payload["ready"],
            tuple(payload["stale"]),
            dict(payload["rejections"]),
        )


@dataclass(slots=True)
class EstimateStateRecord(FlatRecord):
    """The EKF state beyond the pose (the pose itself goes on /pose and /tf)."""

    TOPIC: ClassVar[Topic] = topic("/estimate/state")
    x: float
    y: float
    theta: float
    v: float
    w: float
    gyro_bias: float

    def payload(self) -> dict[str, Any]:
        return {
            "x": self.x,
            "y": self.y,
            "theta": self.theta,
            "v": self.v,
            "w": self.w,
            "gyro_bias": self.gyro_bias,
        }


@dataclass(slots=True)
class ReferenceRecord(FlatRecord):
    """The reference trajectory sample of the tick."""

    TOPIC: ClassVar[Topic] = topic("/reference")
    x: float
    y: float
    theta: float
    vx: float
    vy: float

    def payload(self) -> dict[str, Any]:
        return {"x": self.x, "y": self.y, "theta": self.theta, "vx": self.vx, "vy": self.vy}


@dataclass(slots=True)
class TrackingRecord(FlatRecord):
    """The reference and the tracking errors (Eq. (10)), and the path-frame errors."""

    TOPIC: ClassVar[Topic] = topic("/control/tracking")
    x_d: float
    y_d: float
    theta_d_ref: float
    x_e: float
    y_e: float
    theta_e: float
    cross_track: float
    along_track: float

    def payload(self) -> dict[str, Any]:
        return {
            "x_d": self.x_d,
            "y_d": self.y_d,
            "theta_d_ref": self.theta_d_ref,
            "x_e": self.x_e,
            "y_e": self.y_e,
            "theta_e": self.theta_e,
            "cross_track": self.cross_track,
            "along_track": self.along_track,
        }


@dataclass(slots=True)
class SlidingRecord(FlatRecord):
    """The sliding variables and exponents (Eq. (16)-(21)) and the heading command (Eq. (13))."""

    TOPIC: ClassVar[Topic] = topic("/control/sliding")
    s1: float
    s2: float
    s3: float
    p1: float
    p2: float
    p3: float
    theta_d: float
    dtheta_d: float

    def payload(self) -> dict[str, Any]:
        return {
            "s1": self.s1,
            "s2": self.s2,
            "s3": self.s3,
            "p1": self.p1,
            "p2": self.p2,
            "p3": self.p3,
            "theta_d": self.theta_d,
            "dtheta_d": self.dtheta_d,
        }


@dataclass(slots=True)
class SupervisorStateRecord(FlatRecord):
    """A safety-supervisor transition: the state entered and why."""

    TOPIC: ClassVar[Topic] = topic("/supervisor/state")
    state: str
    reason: str

    def payload(self) -> dict[str, Any]:
        return {"state": self.state, "reason": self.reason}


@dataclass(slots=True)
class EventRecord(FlatRecord):
    """A notable event for the operator, one line at a level: ``info``, ``warning`` or ``error``."""

    TOPIC: ClassVar[Topic] = topic("/events")
    level: str
    text: str

    def payload(self) -> dict[str, Any]:
        return {"level": self.level, "text": self.text}


@dataclass(slots=True)
class LoopTimingRecord(FlatRecord):
    """The fixed-rate loop's timing of one tick [s], and its running overrun and skip counts."""

    TOPIC: ClassVar[Topic] = topic("/loop/timing")
    period: float
    compute: float
    wake_error: float
    overruns: int
    skipped: int
    cpu: float = math.nan  # the loop thread's CPU time in the tick (compute - cpu: waiting for GIL or core)

    def payload(self) -> dict[str, Any]:
        return {
            "period": self.period,
            "compute": self.compute,
            "wake_error": self.wake_error,
            "overruns": self.overruns,
            "skipped": self.skipped,
            "cpu": self.cpu,
        }

    @classmethod
    def from_payload(cls, payload: Mapping[str, Any]) -> Self:
        """As the other records; ``cpu`` is NaN in sessions logged before it was."""
        cpu = payload.get("cpu")
        return cls(
            payload["period"],
            payload["compute"],
            payload["wake_error"],
            payload["overruns"],
            payload["skipped"],
            math.nan if cpu is None else cpu,
        )


@dataclass(slots=True)
class OdometryRecord(FlatRecord):
    """Wheel surface speeds from the chassis, with the frame's rolling counter and E2E verdict."""

    TOPIC: ClassVar[Topic] = topic("/chassis/odometry")
    v_left: float
    v_right: float
    counter: int
    verdict: str

    def payload(self) -> dict[str, Any]:
        return {
            "v_left": self.v_left,
            "v_right": self.v_right,
            "counter": self.counter,
            "verdict": self.verdict,
        }


@dataclass(slots=True)
class ImuRecord(FlatRecord):
    """The chassis IMU: yaw rate and body accelerations."""

    TOPIC: ClassVar[Topic] = topic("/chassis/imu")
    yaw_rate: float
    accel_x: float
    accel_y: float

    def payload(self) -> dict[str, Any]:
        return {"yaw_rate": self.yaw_rate, "accel_x": self.accel_x, "accel_y": self.accel_y}


@dataclass(slots=True)
class ChassisStatusRecord(FlatRecord):
    """The chassis firmware's status: mode name, latched fault bits, battery, last command applied
    and ``command_age`` [s], how long the chassis had held that command when the Status left
    (protocols/SPEC.md 8.4; 0.255 when it cannot tell, and absent in logs written before it was)."""

    TOPIC: ClassVar[Topic] = topic("/chassis/status")
    mode: str
    faults: int
    battery_voltage: float
    last_command_counter: int
    command_age: float = COMMAND_AGE_UNKNOWN

    def payload(self) -> dict[str, Any]:
        return {
            "mode": self.mode,
            "faults": self.faults,
            "battery_voltage": self.battery_voltage,
            "last_command_counter": self.last_command_counter,
            "command_age": self.command_age,
        }


@dataclass(slots=True)
class RoundTripRecord(FlatRecord):
    """One command round trip from the chassis' counter echo, with the window's median and p95
    (docs/CONTROL_LAW.md section 18 Eq. D12-D14)."""

    TOPIC: ClassVar[Topic] = topic("/link/round_trip")
    round_trip: float
    t_status: float
    t_sent: float
    index: int
    median: float
    p95: float
    window: int
    unmatched: int

    def payload(self) -> dict[str, Any]:
        return {
            "round_trip": self.round_trip,
            "t_status": self.t_status,
            "t_sent": self.t_sent,
            "index": self.index,
            "median": self.median,
            "p95": self.p95,
            "window": self.window,
            "unmatched": self.unmatched,
        }


@dataclass(slots=True)
class DelayRecord(FlatRecord):
    """The pose and rates predicted over the dead time, given to the controller (Eq. D2-D6)."""

    TOPIC: ClassVar[Topic] = topic("/control/delay")
    horizon: float
    x: float
    y: float
    theta: float
    v: float
    w: float
    counter: int

    def payload(self) -> dict[str, Any]:
        return {
            "horizon": self.horizon,
            "x": self.x,
            "y": self.y,
            "theta": self.theta,
            "v": self.v,
            "w": self.w,
            "counter": self.counter,
        }


#: builds a payload from the values it was handed (:data:`BUILDERS`)
Build = Callable[..., Mapping[str, Any]]

_RECORD_CLASSES: tuple[type[FlatRecord], ...] = (
    CommandRecord,
    EstimateQualityRecord,
    EstimateStateRecord,
    ReferenceRecord,
    TrackingRecord,
    SlidingRecord,
    SupervisorStateRecord,
    EventRecord,
    LoopTimingRecord,
    OdometryRecord,
    ImuRecord,
    ChassisStatusRecord,
    RoundTripRecord,
    DelayRecord,
)


def _record_builder(cls: type[FlatRecord]) -> Build:
    def build(*values: Any) -> Mapping[str, Any]:
        record: Record = cls(*values)
        return record.payload()

    return build


#: kind number -> (topic, build): the messages a writer process builds itself from the values the
#: loop hands it (:meth:`~orchard_hil.log.process.ProcessLog.write_values`): every record class
#: (its field values, in field order), then /pose and /tf (t_ns, x, y, theta) and /gnss/fix
#: (:func:`~orchard_hil.log.schemas.location_fix`'s positional arguments)
BUILDERS: tuple[tuple[str, Build], ...] = (
    *((cls.TOPIC.name, _record_builder(cls)) for cls in _RECORD_CLASSES),
    ("/pose", pose_in_frame),
    ("/tf", frame_transform),
    ("/gnss/fix", location_fix),
)
POSE, TF, FIX = range(len(_RECORD_CLASSES), len(_RECORD_CLASSES) + 3)
#: record class -> (kind number, its field values as a tuple)
RECORD_KINDS: dict[type, tuple[int, Callable[[Any], tuple[Any, ...]]]] = {
    cls: (k, attrgetter(*cls.field_names())) for k, cls in enumerate(_RECORD_CLASSES)
}


#: sink class -> (hands over values, defers payloads): which of the :class:`ValuesSink` and
#: :class:`DeferringSink` seams it offers, found once per class (a runtime Protocol check walks
#: every member, too slow for each record of a tick)
_SEAMS: dict[type, tuple[bool, bool]] = {}


def _seams(sink: LogSink) -> tuple[bool, bool]:
    cls = type(sink)
    seams = _SEAMS.get(cls)
    if seams is None:
        seams = _SEAMS[cls] = (isinstance(sink, ValuesSink), isinstance(sink, DeferringSink))
    return seams


def hands_values(sink: LogSink) -> TypeGuard[ValuesSink]:
    """Whether ``sink``'s writer builds payloads from plain values (:class:`ValuesSink`)."""
    return _seams(sink)[0]


def defers(sink: LogSink) -> TypeGuard[DeferringSink]:
    """Whether ``sink`` builds deferred payloads on its writer's side (:class:`DeferringSink`)."""
    return _seams(sink)[1]


def write_record(sink: LogSink, t_ns: int, record: Record) -> None:
    """Write ``record`` on its topic at log time ``t_ns`` [ns]: as its field values to a sink that
    builds payloads itself (:class:`ValuesSink`: a ProcessLog's writer process), else as
    :func:`write_payload` says."""
    kind = RECORD_KINDS.get(type(record))
    if kind is not None and hands_values(sink):
        sink.write_values(kind[0], t_ns, kind[1](record))
    else:
        write_payload(sink, record.TOPIC.name, t_ns, record.payload)


def write_values(sink: LogSink, kind: int, t_ns: int, values: tuple[Any, ...]) -> None:
    """Write ``BUILDERS[kind]``'s payload of ``values`` at ``t_ns`` [ns]: built by the sink's writer
    process when it has one (:class:`ValuesSink`), else now."""
    if hands_values(sink):
        sink.write_values(kind, t_ns, values)
    else:
        topic, build = BUILDERS[kind]
        sink.write(topic, t_ns, build(*values))


def write_payload(sink: LogSink, topic: str, t_ns: int, payload: Callable[[], Mapping[str, Any]]) -> None:
    """Write ``payload()`` on ``topic`` at ``t_ns`` [ns]: built now, or, on a sink that defers
    (:class:`DeferringSink`: a BackgroundLog, a ProcessLog), by its writer."""
    if defers(sink):
        sink.write_deferred(topic, t_ns, payload)
    else:
        sink.write(topic, t_ns, payload())


def read_records(session: Session, cls: type[R], *, progress: bool = False) -> Iterator[tuple[int, R]]:
    """(log time [ns], record) of every ``cls`` message of ``session``, in log order."""
    for m in session.iter_messages(cls.TOPIC.name, progress=progress):
        yield m.t_ns, cls.from_payload(m.payload)

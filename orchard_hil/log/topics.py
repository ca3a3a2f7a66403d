"""The registry of session-log topics: every channel a session may hold, with its schema.

One entry per topic; :class:`orchard_hil.log.SessionLog` registers a topic's schema and channel
the first time it is written. Payloads are JSON objects (MCAP message encoding ``json``); the
``/raw/...`` topics (written with ``write_raw``) hold the link's bytes exactly, as base64 beside their
decoding (:mod:`orchard_hil.log.raw`), so a replay can re-decode everything the host received and
sent and Foxglove shows them.

Times: the MCAP log time of every message is the session clock in ns; payload fields are SI with
the unit in the schema's description.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from orchard_hil.log import schemas as s
from orchard_hil.log.errors import UnknownTopic
from orchard_hil.log.raw import RAW_BYTES

JSON = "json"
RAW = "raw"  # written with write_raw: bytes kept as base64 in a JSON message (orchard_hil.log.raw)


@dataclass(frozen=True)
class Topic:
    """One channel of the session log: its name, schema (None for raw bytes) and encoding."""

    name: str
    description: str
    schema: s.JsonSchema | None = field(default=None, repr=False)
    encoding: str = JSON

    @property
    def schema_name(self) -> str:
        return self.schema["title"] if self.schema else ""


def _plain(
    name: str,
    title: str,
    description: str,
    fields: Mapping[str, str],
    types: Mapping[str, str] | None = None,
    optional: Mapping[str, str] | None = None,
) -> Topic:
    """A flat topic; ``optional`` numbers are described but not required (absent in older logs)."""
    schema = s.plain_schema(f"orchard_hil.{title}", description, fields, types)
    for key, doc in (optional or {}).items():
        schema["properties"][key] = {"type": "number", "description": doc}
    return Topic(name, description, schema)


def _raw(name: str, description: str) -> Topic:
    return Topic(name, description, RAW_BYTES, RAW)


_TOPICS = (
    Topic("/pose", "EKF pose estimate", s.POSE_IN_FRAME),
    Topic("/gnss/fix", "GNSS fixes as received", s.LOCATION_FIX),
    Topic("/tf", "map -> base_link from the EKF pose", s.FRAME_TRANSFORM),
    Topic("/path/reference", "the reference path", s.POSES_IN_FRAME),
    Topic("/path/driven", "the path driven so far (EKF poses)", s.POSES_IN_FRAME),
    _plain(
        "/control/command",
        "ControlCommand",
        "drive command sent: after limits (v, w) and before (v_raw, w_raw)",
        {
            "v": "forward speed sent [m/s]",
            "w": "yaw rate sent [rad/s]",
            "v_raw": "controller output before limits [m/s]",
            "w_raw": "controller output before limits [rad/s]",
        },
    ),
    _plain(
        "/control/tracking",
        "Tracking",
        "reference and tracking errors (docs/CONTROL_LAW.md Eq. 10)",
        {
            "x_d": "reference x [m]",
            "y_d": "reference y [m]",
            "theta_d_ref": "reference heading [rad]",
            "x_e": "x - x_d [m]",
            "y_e": "y - y_d [m]",
            "theta_e": "wrap(theta - theta_d) [rad]",
            "cross_track": "signed distance to the path, left positive [m]",
            "along_track": "distance ahead of the reference along the path [m]",
        },
    ),
    _plain(
        "/control/sliding",
        "Sliding",
        "sliding variables and exponents (docs/CONTROL_LAW.md Eq. 16-21)",
        {
            "s1": "x surface [m]",
            "s2": "y surface [m]",
            "s3": "heading surface [rad]",
            "p1": "x exponent [-]",
            "p2": "y exponent [-]",
            "p3": "heading exponent [-]",
            "theta_d": "heading command [rad]",
            "dtheta_d": "its derivative (Eq. 13) [rad/s]",
        },
    ),
    _plain(
        "/reference",
        "Reference",
        "reference trajectory sample",
        {"x": "[m]", "y": "[m]", "theta": "[rad]", "vx": "[m/s]", "vy": "[m/s]"},
    ),
    _plain(
        "/truth",
        "Truth",
        "true pose (simulation or emulator only)",
        {"x": "[m]", "y": "[m]", "theta": "[rad]"},
    ),
    _plain(
        "/chassis/odometry",
        "WheelOdometry",
        "wheel surface speeds from the chassis",
        {
            "v_left": "[m/s]",
            "v_right": "[m/s]",
            "counter": "rolling counter [-]",
            "verdict": "E2E verdict name",
        },
        {"counter": "integer", "verdict": "string"},
    ),
    _plain(
        "/chassis/imu",
        "Imu",
        "IMU from the chassis",
        {"yaw_rate": "about +z [rad/s]", "accel_x": "forward [m/s^2]", "accel_y": "left [m/s^2]"},
    ),
    _plain(
        "/chassis/status",
        "ChassisStatus",
        "chassis firmware status",
        {
            "mode": "firmware mode name",
            "faults": "latched fault bits [-]",
            "battery_voltage": "[V]",
            "last_command_counter": "counter of the last drive command applied [-]",
        },
        {"mode": "string", "faults": "integer", "last_command_counter": "integer"},
        optional={
            "command_age": "how long the chassis had held that command when the Status left [s] "
            "(protocols/SPEC.md 8.4; 0.255: not known; absent in older logs)"
        },
    ),
    _plain(
        "/estimate/state",
        "EstimateState",
        "EKF state beyond the pose",
        {"x": "[m]", "y": "[m]", "theta": "[rad]", "v": "[m/s]", "w": "[rad/s]", "gyro_bias": "[rad/s]"},
    ),
    Topic("/estimate/quality", "EKF uncertainty, readiness and rejections", s.ESTIMATE_QUALITY),
    _plain(
        "/gnss/observation",
        "GnssObservation",
        "GNSS fix in the local ENU frame with its quality",
        {
            "x": "east [m]",
            "y": "north [m]",
            "quality": "GGA fix quality [-]",
            "rtk": "RTK state name",
            "sigma_east": "[m]",
            "sigma_north": "[m]",
        },
        {"quality": "integer", "rtk": "string"},
    ),
    _plain(
        "/loop/timing",
        "LoopTiming",
        "fixed-rate loop timing of one tick",
        {
            "period": "actual dt since the previous tick [s]",
            "compute": "tick compute time [s]",
            "cpu": "CPU time of the loop thread in the tick [s] (compute - cpu: waiting for GIL or core)",
            "wake_error": "wake-up time minus deadline [s]",
            "overruns": "late ticks so far [-]",
            "skipped": "skipped ticks so far [-]",
        },
        {"overruns": "integer", "skipped": "integer"},
    ),
    Topic(
        "/link/counters",
        "link counters snapshot (frames, bytes, rejections by reason, E2E verdicts)",
        s.link_counters_schema(),
    ),
    _plain(
        "/link/round_trip",
        "RoundTrip",
        "command round trip from the chassis' counter echo (docs/CONTROL_LAW.md section 18 Eq. D12-D14)",
        {
            "round_trip": "this sample: Status arrival minus the echoed command's send time [s]",
            "t_status": "Status arrival [s]",
            "t_sent": "send time of the echoed command [s]",
            "index": "echoed command, counted from the first sent [-]",
            "median": "median over the window [s]",
            "p95": "95th percentile over the window [s]",
            "window": "samples in the window [-]",
            "unmatched": "echoes that named no command sent, so far [-]",
        },
        {"index": "integer", "window": "integer", "unmatched": "integer"},
    ),
    _plain(
        "/control/delay",
        "DelayPrediction",
        "pose predicted over the dead time, given to the controller (docs/CONTROL_LAW.md Eq. D2-D6)",
        {
            "horizon": "dead time predicted over [s]",
            "x": "predicted x [m]",
            "y": "predicted y [m]",
            "theta": "predicted heading [rad]",
            "v": "predicted actual forward speed [m/s]",
            "w": "predicted actual yaw rate [rad/s]",
            "counter": "rolling counter of the drive command sent this tick [-]",
        },
        {"counter": "integer"},
    ),
    _plain(
        "/supervisor/state",
        "SupervisorState",
        "safety supervisor transitions",
        {"state": "state name", "reason": "why it changed"},
        {"state": "string", "reason": "string"},
    ),
    _plain(
        "/events",
        "Event",
        "notable events for the operator (e.g. SCHED_FIFO refused)",
        {"level": "info, warning or error", "text": "one line"},
        {"level": "string", "text": "string"},
    ),
    Topic(
        "/tick/inputs",
        "everything one tick consumed, for bit-exact re-runs",
        s.TICK_INPUTS,
    ),
    _raw("/raw/chassis/rx", "bytes received from the chassis link, as read"),
    _raw("/raw/chassis/tx", "bytes sent on the chassis link, one frame per message"),
    _raw("/raw/gnss/rx", "bytes received from the GNSS port, as read"),
)

#: topic name -> Topic
TOPICS: dict[str, Topic] = {t.name: t for t in _TOPICS}


def topic(name: str) -> Topic:
    """The registered topic ``name``; :class:`UnknownTopic` names the known ones otherwise."""
    try:
        return TOPICS[name]
    except KeyError:
        raise UnknownTopic(f"{name}: not a session-log topic (known: {', '.join(TOPICS)})") from None


_JSON_TYPES: dict[str, tuple[type, ...]] = {
    "number": (int, float),
    "integer": (int,),
    "string": (str,),
    "boolean": (bool,),
    "array": (list, tuple),
    "object": (dict,),
}


def payload_problems(name: str, payload: Mapping[str, Any]) -> list[str]:
    """What is wrong with ``payload`` for topic ``name`` (empty when it fits the schema's top level).

    Checks required keys and their JSON types; used by tests and by writers that want to check
    themselves, not on every write (it would cost more than the write itself).
    """
    t = topic(name)
    if t.encoding != JSON or t.schema is None:
        return [f"{name}: raw topic, write bytes with write_raw"]
    problems = []
    props = t.schema.get("properties", {})
    for key in t.schema.get("required", []):
        if key not in payload:
            problems.append(f"{name}: missing {key}")
            continue
        want = props.get(key, {}).get("type")
        value = payload[key]
        if want and value is not None:
            types = _JSON_TYPES[want]
            if not isinstance(value, types) or (isinstance(value, bool) and want in ("number", "integer")):
                problems.append(f"{name}: {key} should be {want}, got {type(value).__name__}")
    return problems

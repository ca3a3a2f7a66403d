"""JSON Schemas of the session log's channels, and builders for the Foxglove well-known payloads.

Foxglove draws a channel without set-up when its schema is named after one of its well-known types
(``foxglove.PoseInFrame``, ``foxglove.LocationFix``, ``foxglove.FrameTransform``,
``foxglove.PosesInFrame``) and the messages follow that type's JSON layout. The schemas below carry
the fields of those types that this product fills (the upstream definitions in foxglove/schemas
``jsonschema/*.json`` have a few more optional ones: colour, lineage, metadata).

Our own channels use plain JSON Schemas: one object of named numbers whose descriptions give the
unit in brackets, built with :func:`plain_schema`.

The builders (:func:`pose_in_frame`, :func:`location_fix`, :func:`frame_transform`,
:func:`poses_in_frame`) turn the product's numbers (ENU metres, yaw in rad, t in ns of the session
clock) into those layouts, so the writers of the log never spell the Foxglove structure by hand.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from typing import Any

JsonSchema = dict[str, Any]

_TIME: JsonSchema = {
    "type": "object",
    "title": "time",
    "properties": {
        "sec": {"type": "integer", "minimum": 0},
        "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999},
    },
}

_VECTOR3: JsonSchema = {
    "title": "foxglove.Vector3",
    "type": "object",
    "properties": {
        axis: {"type": "number", "description": f"{axis} coordinate length [m]"} for axis in "xyz"
    },
    "required": ["x", "y", "z"],
}

_QUATERNION: JsonSchema = {
    "title": "foxglove.Quaternion",
    "type": "object",
    "properties": {axis: {"type": "number", "description": f"{axis} value"} for axis in "xyzw"},
    "required": ["x", "y", "z", "w"],
}

_POSE: JsonSchema = {
    "title": "foxglove.Pose",
    "type": "object",
    "properties": {"position": _VECTOR3, "orientation": _QUATERNION},
    "required": ["position", "orientation"],
}

POSE_IN_FRAME: JsonSchema = {
    "title": "foxglove.PoseInFrame",
    "description": "A timestamped pose for an object or reference frame in 3D space",
    "type": "object",
    "properties": {
        "timestamp": _TIME,
        "frame_id": {"type": "string", "description": "Frame of reference for pose position and orientation"},
        "pose": _POSE,
    },
    "required": ["timestamp", "frame_id", "pose"],
}

POSES_IN_FRAME: JsonSchema = {
    "title": "foxglove.PosesInFrame",
    "description": "An array of timestamped poses for an object or reference frame in 3D space",
    "type": "object",
    "properties": {
        "timestamp": _TIME,
        "frame_id": {"type": "string", "description": "Frame of reference for pose position and orientation"},
        "poses": {"type": "array", "items": _POSE, "description": "Poses in 3D space"},
    },
    "required": ["timestamp", "frame_id", "poses"],
}

FRAME_TRANSFORM: JsonSchema = {
    "title": "foxglove.FrameTransform",
    "description": "A transform between two reference frames in 3D space",
    "type": "object",
    "properties": {
        "timestamp": _TIME,
        "parent_frame_id": {"type": "string", "description": "Name of the parent frame"},
        "child_frame_id": {"type": "string", "description": "Name of the child frame"},
        "translation": _VECTOR3,
        "rotation": _QUATERNION,
    },
    "required": ["timestamp", "parent_frame_id", "child_frame_id", "translation", "rotation"],
}

LOCATION_FIX: JsonSchema = {
    "title": "foxglove.LocationFix",
    "description": "A navigation satellite fix for any Global Navigation Satellite System",
    "type": "object",
    "properties": {
        "timestamp": _TIME,
        "frame_id": {"type": "string", "description": "Frame for the sensor"},
        "latitude": {"type": "number", "description": "Latitude in degrees"},
        "longitude": {"type": "number", "description": "Longitude in degrees"},
        "altitude": {"type": "number", "description": "Altitude in meters"},
        "position_covariance": {
            "type": "array",
            "items": {"type": "number"},
            "minItems": 9,
            "maxItems": 9,
            "description": "Position covariance (m^2), ENU, row-major",
        },
        "position_covariance_type": {
            "title": "foxglove.PositionCovarianceType",
            "oneOf": [
                {"title": "UNKNOWN", "const": 0},
                {"title": "APPROXIMATED", "const": 1},
                {"title": "DIAGONAL_KNOWN", "const": 2},
                {"title": "KNOWN", "const": 3},
            ],
        },
    },
    "required": [
        "timestamp",
        "frame_id",
        "latitude",
        "longitude",
        "altitude",
        "position_covariance",
        "position_covariance_type",
    ],
}

#: position_covariance_type values of foxglove.LocationFix
COVARIANCE_UNKNOWN = 0
COVARIANCE_DIAGONAL_KNOWN = 2


def plain_schema(
    title: str, description: str, fields: Mapping[str, str], types: Mapping[str, str] | None = None
) -> JsonSchema:
    """A JSON Schema for one flat object: ``fields`` maps name -> description with its unit.

    ``types`` overrides the JSON type of a field (default ``"number"``). Extra properties are
    allowed, so a writer may add a field without breaking old readers.
    """
    types = types or {}
    return {
        "title": title,
        "description": description,
        "type": "object",
        "properties": {
            name: {"type": types.get(name, "number"), "description": doc} for name, doc in fields.items()
        },
        "required": list(fields),
    }


def timestamp(t_ns: int) -> dict[str, int]:
    """A Foxglove ``time`` from nanoseconds of the session clock (>= 0)."""
    sec, nsec = divmod(int(t_ns), 1_000_000_000)
    return {"sec": sec, "nsec": nsec}


def yaw_quaternion(theta: float) -> dict[str, float]:
    """The unit quaternion of a rotation by ``theta`` [rad] about +z (up)."""
    half = 0.5 * theta
    return {"x": 0.0, "y": 0.0, "z": math.sin(half), "w": math.cos(half)}


def quaternion_yaw(q: Mapping[str, float]) -> float:
    """The inverse of :func:`yaw_quaternion`: yaw [rad] in (-pi, pi] of a rotation about +z."""
    yaw = 2.0 * math.atan2(q["z"], q["w"])
    return math.atan2(math.sin(yaw), math.cos(yaw)) if yaw != math.pi else yaw


def _pose(x: float, y: float, theta: float) -> dict[str, Any]:
    return {"position": {"x": x, "y": y, "z": 0.0}, "orientation": yaw_quaternion(theta)}


def pose_in_frame(t_ns: int, x: float, y: float, theta: float, frame_id: str = "map") -> dict[str, Any]:
    """A ``foxglove.PoseInFrame`` payload: planar pose x, y [m] (ENU), heading theta [rad]."""
    return {"timestamp": timestamp(t_ns), "frame_id": frame_id, "pose": _pose(x, y, theta)}


def poses_in_frame(
    t_ns: int, poses: Iterable[tuple[float, float, float]], frame_id: str = "map"
) -> dict[str, Any]:
    """A ``foxglove.PosesInFrame`` payload from (x [m], y [m], theta [rad]) triples (a path)."""
    return {
        "timestamp": timestamp(t_ns),
        "frame_id": frame_id,
        "poses": [_pose(float(x), float(y), float(th)) for x, y, th in poses],
    }


def frame_transform(
    t_ns: int, x: float, y: float, theta: float, parent: str = "map", child: str = "base_link"
) -> dict[str, Any]:
    """A ``foxglove.FrameTransform`` payload placing ``child`` at (x, y) [m] with yaw theta [rad]."""
    return {
        "timestamp": timestamp(t_ns),
        "parent_frame_id": parent,
        "child_frame_id": child,
        "translation": {"x": x, "y": y, "z": 0.0},
        "rotation": yaw_quaternion(theta),
    }


def location_fix(
    t_ns: int,
    latitude: float,
    longitude: float,
    altitude: float,
    sigma_east: float | None = None,
    sigma_north: float | None = None,
    sigma_up: float | None = None,
    frame_id: str = "gnss",
) -> dict[str, Any]:
    """A ``foxglove.LocationFix`` payload: WGS-84 degrees, altitude [m], 1-sigma errors [m] (from GST).

    Without sigmas the covariance is all zeros with type UNKNOWN, as the Foxglove type prescribes.
    """
    if sigma_east is None or sigma_north is None:
        cov, kind = [0.0] * 9, COVARIANCE_UNKNOWN
    else:
        up = sigma_up if sigma_up is not None else 0.0
        cov = [sigma_east**2, 0.0, 0.0, 0.0, sigma_north**2, 0.0, 0.0, 0.0, up**2]
        kind = COVARIANCE_DIAGONAL_KNOWN
    return {
        "timestamp": timestamp(t_ns),
        "frame_id": frame_id,
        "latitude": latitude,
        "longitude": longitude,
        "altitude": altitude,
        "position_covariance": cov,
        "position_covariance_type": kind,
    }


# ---- our own channels whose fields are not flat numbers ------------------------------------------
# Foxglove's JSON Schema parser needs "properties" on every object and "items" of a primitive or
# object type on every array (no arrays of arrays, no "type" lists such as ["number", "null"]);
# tests/log/test_foxglove_schemas.py checks every channel against those rules.

#: what a CAN receiver rejects a payload for (protocols.codec)
CAN_REASONS = ("unknown_id", "length", "e2e_crc", "range")
#: the sensors the estimator counts rejections for (orchard_hil.estimation.estimator)
ESTIMATOR_SENSORS = ("odometry", "gyro", "gnss", "gnss_heading", "gnss_course")


def _counts(doc: str, keys: Iterable[str]) -> JsonSchema:
    """An object of counts by name: the known names typed, any other name allowed (an integer)."""
    return {
        "type": "object",
        "description": doc,
        "properties": {k: {"type": "integer", "minimum": 0} for k in keys},
        "additionalProperties": {"type": "integer", "minimum": 0},
    }


ESTIMATE_QUALITY: JsonSchema = {
    "title": "orchard_hil.EstimateQuality",
    "description": "EKF uncertainty, readiness and rejections; the sigmas are absent until the pose is "
    "ready (the filter has no finite figure before its first fix)",
    "type": "object",
    "properties": {
        "sigma_xy": {"type": "number", "minimum": 0, "description": "1-sigma position [m]"},
        "sigma_theta": {"type": "number", "minimum": 0, "description": "1-sigma heading [rad]"},
        "ready": {"type": "boolean", "description": "usable for control"},
        "stale": {"type": "array", "items": {"type": "string"}, "description": "names of sensors gone stale"},
        "rejections": _counts("rejected measurements by sensor [-]", ESTIMATOR_SENSORS),
    },
    "required": ["ready", "stale", "rejections"],
}


def estimate_quality(
    sigma_xy: float, sigma_theta: float, ready: bool, stale: Iterable[str], rejections: Mapping[str, int]
) -> dict[str, Any]:
    """A ``/estimate/quality`` payload: a sigma that is not finite (before the first fix) is left out
    rather than written as null, so every message fits :data:`ESTIMATE_QUALITY`."""
    out: dict[str, Any] = {"ready": bool(ready), "stale": sorted(stale), "rejections": dict(rejections)}
    if math.isfinite(sigma_xy):
        out["sigma_xy"] = sigma_xy
    if math.isfinite(sigma_theta):
        out["sigma_theta"] = sigma_theta
    return out


def link_counters_schema() -> JsonSchema:
    """``/link/counters``: :class:`protocols.link.base.LinkCounters`, every field typed."""
    import dataclasses

    from protocols.e2e import E2EVerdict
    from protocols.framing import REJECT_REASONS as FRAME_REASONS
    from protocols.link.base import LinkCounters
    from protocols.signing import AUTH_REJECT_REASONS

    docs = {
        "frames_in": "frames that decoded, whatever their E2E verdict [-]",
        "frames_out": "frames written [-]",
        "bytes_in": "bytes read [bytes]",
        "bytes_out": "bytes written [bytes]",
        "rx_overflow": "received frames dropped: nobody read them in time [-]",
        "disconnects": "times the port vanished [-]",
        "reconnects": "times it was reopened [-]",
        "tap_errors": "raw-bytes log writes that failed [-]",
    }
    keys = {
        "rejected": (*FRAME_REASONS, *CAN_REASONS, *AUTH_REJECT_REASONS, "orphan_signature"),
        "e2e": tuple(v.value for v in E2EVerdict),
        "tx_dropped": ("timeout", "disconnected"),
    }
    props: dict[str, JsonSchema] = {}
    for f in dataclasses.fields(LinkCounters):
        if f.name in keys:
            props[f.name] = _counts(f"{f.name.replace('_', ' ')} by reason [-]", keys[f.name])
        else:
            props[f.name] = {"type": "integer", "minimum": 0, "description": docs.get(f.name, "[-]")}
    return {
        "title": "orchard_hil.LinkCounters",
        "description": "link counters snapshot (frames, bytes, rejections by reason, E2E verdicts)",
        "type": "object",
        "properties": props,
        "required": list(props),
    }


def _rows(
    doc: str,
    fields: Mapping[str, tuple[str, str]],
    optional: Mapping[str, tuple[str, str]] | None = None,
) -> JsonSchema:
    """An array of objects with these required ``fields`` (and ``optional`` ones, which older logs
    lack), each name -> (JSON type, description)."""
    every = {**fields, **(optional or {})}
    return {
        "type": "array",
        "description": doc,
        "items": {
            "type": "object",
            "properties": {name: {"type": t, "description": d} for name, (t, d) in every.items()},
            "required": list(fields),
        },
    }


TICK_INPUTS: JsonSchema = {
    "title": "orchard_hil.TickInputs",
    "description": "everything one tick consumed, for bit-exact re-runs",
    "type": "object",
    "properties": {
        "t": {"type": "number", "description": "session time of the tick [s]"},
        "dt": {"type": "number", "description": "time since the previous tick [s]"},
        "odometry": _rows(
            "wheel odometry received",
            {
                "t": ("number", "arrival [s]"),
                "v_left": ("number", "[m/s]"),
                "v_right": ("number", "[m/s]"),
            },
        ),
        "imu": _rows(
            "IMU samples received",
            {
                "t": ("number", "arrival [s]"),
                "yaw_rate": ("number", "[rad/s]"),
                "accel_x": ("number", "[m/s^2]"),
                "accel_y": ("number", "[m/s^2]"),
            },
        ),
        "status": _rows(
            "chassis Status messages received",
            {
                "t": ("number", "arrival [s]"),
                "mode": ("integer", "firmware mode [-]"),
                "faults": ("integer", "latched fault bits [-]"),
                "battery_voltage": ("number", "[V]"),
                "last_command_counter": ("integer", "[-]"),
            },
            optional={"command_age": ("number", "[s] (SPEC.md 8.4; 0.255: not known; absent in older logs)")},
        ),
        "gnss": {
            "type": "array",
            "description": "GNSS bytes read",
            "items": {
                "type": "object",
                "properties": {
                    "t": {"type": "number", "description": "arrival [s]"},
                    "data": {"type": "string", "contentEncoding": "base64", "description": "NMEA bytes"},
                },
                "required": ["t", "data"],
            },
        },
        "handshake_ok": {"type": "boolean", "description": "the chassis' Version matched"},
        "stop_requested": {"type": "boolean", "description": "Ctrl-C or SIGTERM seen"},
        "resume_requested": {"type": "boolean", "description": "the operator asked to leave FAULT"},
        "versions": {
            "type": "array",
            "description": "arrival [s] of each chassis Version after the handshake (absent in older logs)",
            "items": {"type": "number"},
        },
    },
    "required": [
        "t",
        "dt",
        "odometry",
        "imu",
        "status",
        "gnss",
        "handshake_ok",
        "stop_requested",
        "resume_requested",
    ],
}

"""Ground truth to its own MCAP file, so an estimator and a tracker can be scored against it.

Channels (JSON encoding): ``/truth`` {t, x, y, theta, v_left, v_right, v, w, disturbance, t_mono_ns}
(the session log's ``/truth`` fields and more), ``/truth/pose`` as ``foxglove.PoseInFrame`` in frame
``enu`` so Foxglove draws it next to the host's ``/pose``, and ``/tf`` a ``foxglove.FrameTransform``
from the session's ``map`` to ``enu`` (with each flush, so a viewer that seeks finds one).

Clocks: the caller passes the monotonic clock (``time.monotonic_ns()``, which the host also reads on
the same machine); log times are Unix time like the session log's (ns since 1970, mapped from the
monotonic clock with one offset taken when the file is opened, so they never jump), and the
monotonic time of each sample is kept in ``/truth``'s ``t_mono_ns`` for alignment with the host's
``clock`` metadata. The metadata record ``clock`` holds that offset (``monotonic_t0_ns``,
``unix_t0_ns``). ``t`` is the emulator's own clock [s]. Opened together with the session log in
Foxglove, both lie on one time line.

The ``map`` frame is the host's ENU frame about its ``[estimator.datum]``; ``enu`` is the
emulator's about ``[emulator.datum]``. The transform places the emulator's origin in the map frame
(pymap3d, WGS-84) and turns by the meridian convergence between the two (tiny within an orchard):
``map_datum`` gives the host's datum; without it the two are taken to be the same point (the shipped
scenarios use one datum for both; a ``first_fix`` host datum is within a GNSS error of the robot's
start, which this file cannot know). The open chunk is flushed at least every ``flush_interval`` so a
killed emulator loses at most about that much.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Any

import pymap3d
from mcap.writer import Writer

from emulator.errors import EmulatorError
from emulator.world import Truth

_TRUTH_SCHEMA = {
    "type": "object",
    "title": "orchard_hil.Truth",
    "properties": {name: {"type": "number"} for name in Truth.__slots__}
    | {"t_mono_ns": {"type": "integer", "description": "monotonic clock of the sample [ns]"}},
    "required": [*Truth.__slots__, "t_mono_ns"],
}

_XYZ = {"type": "object", "properties": {k: {"type": "number"} for k in "xyz"}, "required": list("xyz")}
_XYZW = {"type": "object", "properties": {k: {"type": "number"} for k in "xyzw"}, "required": list("xyzw")}
_TIME = {
    "type": "object",
    "properties": {"sec": {"type": "integer", "minimum": 0}, "nsec": {"type": "integer", "minimum": 0}},
    "required": ["sec", "nsec"],
}
_TRANSFORM_SCHEMA = {
    "title": "foxglove.FrameTransform",
    "type": "object",
    "properties": {
        "timestamp": _TIME,
        "parent_frame_id": {"type": "string"},
        "child_frame_id": {"type": "string"},
        "translation": _XYZ,
        "rotation": _XYZW,
    },
    "required": ["timestamp", "parent_frame_id", "child_frame_id", "translation", "rotation"],
}

_POSE_SCHEMA = {
    "title": "foxglove.PoseInFrame",
    "type": "object",
    "properties": {
        "timestamp": _TIME,
        "frame_id": {"type": "string"},
        "pose": {
            "type": "object",
            "properties": {"position": _XYZ, "orientation": _XYZW},
            "required": ["position", "orientation"],
        },
    },
    "required": ["timestamp", "frame_id", "pose"],
}


def map_to_enu(
    emulator_datum: tuple[float, float, float], map_datum: tuple[float, float, float]
) -> tuple[float, float, float]:
    """(x, y [m], yaw [rad]) of the emulator's ENU frame in the host's: its origin's ENU position
    about ``map_datum`` and the meridian convergence (lat, lon [deg], alt [m] each)."""
    lat, lon, alt = emulator_datum
    e, n, _ = pymap3d.geodetic2enu(lat, lon, alt, *map_datum)
    yaw = math.radians(lon - map_datum[1]) * math.sin(math.radians(0.5 * (lat + map_datum[0])))
    return float(e), float(n), yaw


def pose_in_frame(t_ns: int, x: float, y: float, theta: float, frame_id: str = "enu") -> dict[str, Any]:
    """A foxglove.PoseInFrame message for a planar pose (yaw ``theta`` [rad] about +z)."""
    return {
        "timestamp": {"sec": t_ns // 1_000_000_000, "nsec": t_ns % 1_000_000_000},
        "frame_id": frame_id,
        "pose": {
            "position": {"x": x, "y": y, "z": 0.0},
            "orientation": {"x": 0.0, "y": 0.0, "z": math.sin(0.5 * theta), "w": math.cos(0.5 * theta)},
        },
    }


class TruthRecorder:
    """Writes :class:`Truth` samples to an MCAP file; a context manager. ``metadata`` (for example
    the emulator's config) is stored as an MCAP metadata record named ``emulator``."""

    def __init__(
        self,
        path: str | Path,
        *,
        metadata: dict[str, str] | None = None,
        flush_interval: float = 1.0,
        datum: tuple[float, float, float] | None = None,
        map_datum: tuple[float, float, float] | None = None,
    ) -> None:
        self.path = Path(path)
        try:
            self._file = self.path.open("wb")
        except OSError as err:
            raise EmulatorError(f"{self.path}: cannot create the truth file ({err.strerror})") from err
        self._writer = Writer(self._file)
        self._writer.start(profile="", library="orchard-hil emulator")
        truth_schema = self._writer.register_schema(
            "orchard_hil.Truth", "jsonschema", json.dumps(_TRUTH_SCHEMA).encode()
        )
        pose_schema = self._writer.register_schema(
            "foxglove.PoseInFrame", "jsonschema", json.dumps(_POSE_SCHEMA).encode()
        )
        transform_schema = self._writer.register_schema(
            "foxglove.FrameTransform", "jsonschema", json.dumps(_TRANSFORM_SCHEMA).encode()
        )
        self._truth = self._writer.register_channel("/truth", "json", truth_schema)
        self._pose = self._writer.register_channel("/truth/pose", "json", pose_schema)
        self._tf = self._writer.register_channel("/tf", "json", transform_schema)
        self._map_to_enu = (
            map_to_enu(datum, map_datum) if datum is not None and map_datum is not None else (0.0, 0.0, 0.0)
        )
        self._tf_count = 0
        self._mono_t0 = time.monotonic_ns()
        self._unix_t0 = time.time_ns()
        self._writer.add_metadata(
            "clock", {"monotonic_t0_ns": str(self._mono_t0), "unix_t0_ns": str(self._unix_t0)}
        )
        if metadata:
            self._writer.add_metadata("emulator", metadata)
        self._flush_interval_ns = int(flush_interval * 1e9)
        self._last_flush_ns: int | None = None
        self.count = 0  # samples written
        self._closed = False

    def unix_ns(self, t_mono_ns: int) -> int:
        """The log time (Unix [ns]) of monotonic time ``t_mono_ns`` [ns]."""
        return self._unix_t0 + (t_mono_ns - self._mono_t0)

    def _transform(self, t_ns: int) -> None:
        x, y, yaw = self._map_to_enu
        message = {
            "timestamp": {"sec": t_ns // 1_000_000_000, "nsec": t_ns % 1_000_000_000},
            "parent_frame_id": "map",
            "child_frame_id": "enu",
            "translation": {"x": x, "y": y, "z": 0.0},
            "rotation": {"x": 0.0, "y": 0.0, "z": math.sin(0.5 * yaw), "w": math.cos(0.5 * yaw)},
        }
        self._writer.add_message(
            self._tf,
            log_time=t_ns,
            publish_time=t_ns,
            sequence=self._tf_count,
            data=json.dumps(message).encode(),
        )
        self._tf_count += 1

    def record(self, t_mono_ns: int, truth: Truth) -> None:
        """Write one sample taken at monotonic time ``t_mono_ns`` [ns] (logged at its Unix time);
        flushes the chunk when it is due."""
        t_ns = self.unix_ns(t_mono_ns)
        if self._tf_count == 0:
            self._transform(t_ns)
        payload: dict[str, Any] = {name: getattr(truth, name) for name in Truth.__slots__}
        payload["t_mono_ns"] = int(t_mono_ns)
        self._writer.add_message(
            self._truth,
            log_time=t_ns,
            publish_time=t_ns,
            sequence=self.count,
            data=json.dumps(payload).encode(),
        )
        pose = pose_in_frame(t_ns, truth.x, truth.y, truth.theta)
        self._writer.add_message(
            self._pose, log_time=t_ns, publish_time=t_ns, sequence=self.count, data=json.dumps(pose).encode()
        )
        self.count += 1
        if self._last_flush_ns is None:
            self._last_flush_ns = t_ns
        elif t_ns - self._last_flush_ns >= self._flush_interval_ns:
            self._transform(t_ns)
            self._writer.flush()
            self._last_flush_ns = t_ns

    def close(self) -> None:
        """Finish the file (summary and footer); safe to call twice."""
        if self._closed:
            return
        self._closed = True
        try:
            self._writer.finish()
        finally:
            self._file.close()

    def __enter__(self) -> TruthRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

"""Ground truth to its own MCAP file, so an estimator and a tracker can be scored against it.

Channels (JSON encoding): ``/truth`` {t, x, y, theta, v_left, v_right, v, w, disturbance}
(the session log's ``/truth`` fields and more), ``/truth/pose`` as ``foxglove.PoseInFrame`` in frame
``enu`` so Foxglove draws it next to the host's ``/pose``. Log times are the caller's nanoseconds
(the server passes ``time.monotonic_ns()``, the clock the host stamps its log with on the same
machine); ``t`` is the emulator's own clock [s]. The open chunk is flushed at least every
``flush_interval`` so a killed emulator loses at most about that much.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from mcap.writer import Writer

from emulator.errors import EmulatorError
from emulator.world import Truth

_TRUTH_SCHEMA = {
    "type": "object",
    "title": "orchard_hil.Truth",
    "properties": {name: {"type": "number"} for name in Truth.__slots__},
}

_POSE_SCHEMA = {
    "title": "foxglove.PoseInFrame",
    "type": "object",
    "properties": {
        "timestamp": {
            "type": "object",
            "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}},
        },
        "frame_id": {"type": "string"},
        "pose": {
            "type": "object",
            "properties": {
                "position": {"type": "object", "properties": {k: {"type": "number"} for k in "xyz"}},
                "orientation": {"type": "object", "properties": {k: {"type": "number"} for k in "xyzw"}},
            },
        },
    },
}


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
        self, path: str | Path, *, metadata: dict[str, str] | None = None, flush_interval: float = 1.0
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
        self._truth = self._writer.register_channel("/truth", "json", truth_schema)
        self._pose = self._writer.register_channel("/truth/pose", "json", pose_schema)
        if metadata:
            self._writer.add_metadata("emulator", metadata)
        self._flush_interval_ns = int(flush_interval * 1e9)
        self._last_flush_ns: int | None = None
        self.count = 0  # samples written
        self._closed = False

    def record(self, t_ns: int, truth: Truth) -> None:
        """Write one sample with log time ``t_ns`` [ns]; flushes the chunk when it is due."""
        payload = {name: getattr(truth, name) for name in Truth.__slots__}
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

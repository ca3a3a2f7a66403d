"""A waypoint file turned into a time-parametrised trajectory with smooth (filleted) corners.

File format: UTF-8 CSV with a header row naming the columns, ``#`` comments and blank lines ignored.
Either ``x,y`` (local ENU metres) or ``lat,lon`` (degrees, optional ``alt`` [m]); geodetic
points are mapped to the local ENU frame of a datum (default: the first waypoint) with the
estimator's :class:`~orchard_hil.estimation.geodesy.LocalFrame` (pymap3d).

Each interior corner is replaced by a circular arc of ``corner_radius`` tangent to both legs; the
radius shrinks where a leg is too short to hold the tangent points (half of each leg, the whole
of the first and last), so the path stays C1 and never overshoots a waypoint's neighbours.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

from orchard_hil.errors import OrchardHilError
from orchard_hil.trajectory.path_trajectory import PathTrajectory
from orchard_hil.trajectory.segments import Segment, SegmentPath

_MIN_LEG = 1e-6  # [m] legs shorter than this are duplicate waypoints
MAX_EXTENT = (
    1e6  # [m] farther from its origin a local (flat) ENU frame means nothing: a waypoint there is an error
)


class TrajectoryError(OrchardHilError):
    """A reference trajectory cannot be built: a malformed waypoint file, a path folding back."""


def read_waypoints(path: str | Path, datum: tuple[float, float, float] | None = None) -> np.ndarray:
    """The (N, 2) local ENU points [m] of a waypoint CSV file."""
    p = Path(path)
    try:
        text = p.read_bytes().decode("utf-8-sig")  # a spreadsheet's export may start with a BOM
    except OSError as err:
        raise TrajectoryError(f"{p}: cannot read waypoint file ({err.strerror})") from err
    except UnicodeDecodeError as err:
        raise TrajectoryError(f"{p}: not a UTF-8 text file (byte {err.start}: {err.reason})") from err
    rows = [
        (n, line)
        for n, line in enumerate(text.splitlines(), 1)
        if line.strip() and not line.lstrip().startswith("#")
    ]
    if not rows:
        raise TrajectoryError(f"{p}: no waypoints")
    header = [h.strip().lower() for h in _fields(p, *rows[0])]
    if {"x", "y"} <= set(header):
        cols, geodetic = [header.index("x"), header.index("y")], False
    elif {"lat", "lon"} <= set(header):
        cols = [header.index("lat"), header.index("lon")] + ([header.index("alt")] if "alt" in header else [])
        geodetic = True
    else:
        raise TrajectoryError(
            f"{p}:{rows[0][0]}: header must name columns x,y or lat,lon, got {_shown(','.join(header))}"
        )
    values = []
    for n, line in rows[1:]:
        fields = _fields(p, n, line)
        try:
            row = [float(fields[c]) for c in cols]
        except (IndexError, ValueError):
            raise TrajectoryError(
                f"{p}:{n}: expected numbers in columns {','.join(header[c] for c in cols)}, got "
                f"{_shown(line)}"
            ) from None
        if not all(math.isfinite(v) for v in row):
            raise TrajectoryError(f"{p}:{n}: non-finite value in {_shown(line)}")
        if geodetic and not (-90.0 <= row[0] <= 90.0 and -180.0 <= row[1] <= 180.0):
            raise TrajectoryError(f"{p}:{n}: latitude/longitude out of range in {_shown(line)}")
        values.append(row)
    if len(values) < 2:
        raise TrajectoryError(f"{p}: needs at least 2 waypoints, got {len(values)}")
    if geodetic:
        from orchard_hil.estimation.geodesy import Datum, LocalFrame

        lat0, lon0, alt0 = (
            datum
            if datum is not None
            else (values[0][0], values[0][1], values[0][2] if len(cols) > 2 else 0.0)
        )
        frame = LocalFrame(Datum(lat0, lon0, alt0))
        points = np.array([frame.to_enu(v[0], v[1], v[2] if len(v) > 2 else alt0)[:2] for v in values])
    else:
        points = np.array(values)
    far = np.flatnonzero(~(np.abs(points) <= MAX_EXTENT).all(axis=1))
    if far.size:
        n = rows[1 + far[0]][0]
        raise TrajectoryError(
            f"{p}:{n}: waypoint more than {MAX_EXTENT / 1e3:g} km from the local frame's origin "
            f"(at {np.abs(points[far[0]]).max():.3g} m)"
        )
    return points


def _fields(p: Path, n: int, line: str) -> list[str]:
    """The CSV fields of line ``n``; a row the csv module refuses is a TrajectoryError."""
    try:
        return next(csv.reader([line]))
    except csv.Error as err:  # e.g. a field longer than csv.field_size_limit()
        raise TrajectoryError(f"{p}:{n}: not a CSV row ({err})") from err


def _shown(line: str, limit: int = 60) -> str:
    """A line as quoted in an error message: stripped and cut to ``limit`` characters."""
    text = line.strip()
    return repr(text) if len(text) <= limit else repr(text[:limit]) + f"... ({len(text)} characters)"


def fillet_path(points: np.ndarray, corner_radius: float) -> SegmentPath:
    """Lines between the points with each interior corner rounded by an arc (radius <= corner_radius)."""
    pts = [tuple(map(float, p)) for p in points]
    legs = []
    for i in range(len(pts) - 1):
        dx, dy = pts[i + 1][0] - pts[i][0], pts[i + 1][1] - pts[i][1]
        length = math.hypot(dx, dy)
        if length < _MIN_LEG:
            raise TrajectoryError(f"waypoint {i + 2} repeats waypoint {i + 1}")
        legs.append((math.atan2(dy, dx), length))
    segments: list[Segment] = []
    x, y = pts[0]
    last = len(legs) - 1
    for i in range(1, len(pts) - 1):
        (h_in, l_in), (h_out, l_out) = legs[i - 1], legs[i]
        turn = math.remainder(h_out - h_in, 2.0 * math.pi)
        if abs(turn) > math.pi - 1e-6:
            raise TrajectoryError(f"waypoint {i + 1}: the path folds back on itself (a 180 degree turn)")
        half = math.tan(0.5 * abs(turn))
        tangent = corner_radius * half
        room_in = l_in if i - 1 == 0 else 0.5 * l_in
        room_out = l_out if i == last else 0.5 * l_out
        tangent = min(tangent, room_in, room_out)
        cx, cy = pts[i]
        ex, ey = cx - tangent * math.cos(h_in), cy - tangent * math.sin(h_in)
        line = math.hypot(ex - x, ey - y)
        if line > _MIN_LEG:
            segments.append(Segment(x, y, h_in, line, 0.0))
        if half > 1e-12 and tangent > 0:
            radius = tangent / half
            segments.append(Segment(ex, ey, h_in, radius * abs(turn), math.copysign(1.0 / radius, turn)))
        x, y = cx + tangent * math.cos(h_out), cy + tangent * math.sin(h_out)
    h_last = legs[-1][0]
    line = math.hypot(pts[-1][0] - x, pts[-1][1] - y)
    if line > _MIN_LEG or not segments:
        segments.append(Segment(x, y, h_last, line, 0.0))
    return SegmentPath(segments)


def from_waypoint_file(
    path: str | Path,
    speed: float,
    corner_radius: float = 1.0,
    acceleration: float = 0.0,
    datum: tuple[float, float, float] | None = None,
) -> PathTrajectory:
    """The waypoints of ``path`` driven at ``speed`` [m/s] with corners of ``corner_radius`` [m]."""
    trajectory = PathTrajectory(fillet_path(read_waypoints(path, datum), corner_radius), speed, acceleration)
    if not math.isfinite(trajectory.duration):
        raise TrajectoryError(
            f"{path}: at {speed:g} m/s the {trajectory.path.length:.6g} m path takes forever"
        )
    return trajectory

"""Tracking metrics over sampled signals (docs/CONTROL_LAW.md section 10). Pure: arrays in, numbers out.

Integrals use the trapezoidal rule over the given sample times, so the figures do not depend on
the sampling rate beyond the integration error.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

ArrayLike = np.ndarray | list[float]


def iae(t: ArrayLike, e: ArrayLike) -> float:
    """Integral of |e| dt."""
    return float(np.trapezoid(np.abs(e), t))


def ise(t: ArrayLike, e: ArrayLike) -> float:
    """Integral of e^2 dt."""
    e = np.asarray(e, dtype=float)
    return float(np.trapezoid(e * e, t))


def itae(t: ArrayLike, e: ArrayLike) -> float:
    """Integral of t |e| dt (t from the first sample's time)."""
    t = np.asarray(t, dtype=float)
    return float(np.trapezoid((t - t[0]) * np.abs(e), t))


def settling_time(t: ArrayLike, e: ArrayLike, tolerance: float) -> float | None:
    """The earliest sample time after which |e| <= tolerance up to the last sample (relative to
    the first sample's time); None if the last sample is outside the band."""
    t = np.asarray(t, dtype=float)
    outside = np.nonzero(np.abs(np.asarray(e, dtype=float)) > tolerance)[0]
    if len(outside) == 0:
        return 0.0
    last = int(outside[-1])
    if last == len(t) - 1:
        return None
    return float(t[last + 1] - t[0])


def variation_rate(t: ArrayLike, x: ArrayLike) -> float:
    """Chattering: total variation per second, sum |x_k - x_(k-1)| / T."""
    t = np.asarray(t, dtype=float)
    span = float(t[-1] - t[0])
    if span <= 0:
        return 0.0
    return float(np.sum(np.abs(np.diff(np.asarray(x, dtype=float)))) / span)


_COARSE = 16  # every 16th vertex in the coarse search


def _nearest_vertices(path: np.ndarray, points: np.ndarray, chunk: int) -> np.ndarray:
    """Index of the path vertex nearest to each point.

    Brute force over every ``_COARSE``-th vertex, then over the 4 * ``_COARSE`` + 1 vertices around
    the coarse winner. Exact unless another part of the path comes within about ``_COARSE``
    vertex spacings of the true nearest distance (2 m rows, 5 cm spacing: deviations below ~0.6 m).
    """
    coarse = path[::_COARSE]
    out = np.empty(len(points), dtype=np.intp)
    offsets = np.arange(-2 * _COARSE, 2 * _COARSE + 1)
    for lo in range(0, len(points), chunk):
        q = points[lo : lo + chunk]
        c = np.argmin((q[:, :1] - coarse[:, 0]) ** 2 + (q[:, 1:] - coarse[:, 1]) ** 2, axis=1) * _COARSE
        idx = np.clip(c[:, None] + offsets, 0, len(path) - 1)
        cand = path[idx]
        dist2 = (cand[..., 0] - q[:, :1]) ** 2 + (cand[..., 1] - q[:, 1:]) ** 2
        out[lo : lo + chunk] = idx[np.arange(len(q)), np.argmin(dist2, axis=1)]
    return out


def project_onto_path(
    path: np.ndarray, points: np.ndarray, chunk: int = 512
) -> tuple[np.ndarray, np.ndarray]:
    """(along, cross) of each point against a polyline ``path`` (N, 2) with dense vertices.

    along [m]: arc length of the closest point on the path; cross [m]: signed distance to it,
    positive to the left of the path's direction (ENU: CCW). The closest vertex is found coarse to
    fine (see :func:`_nearest_vertices`), then the point is projected onto the two segments that
    meet there; for vertices a few cm apart on a smooth path this is the exact foot point.
    """
    path = np.asarray(path, dtype=float)
    points = np.atleast_2d(np.asarray(points, dtype=float))
    d = np.diff(path, axis=0)
    seg_len = np.maximum(np.hypot(d[:, 0], d[:, 1]), 1e-300)
    arc = np.concatenate(([0.0], np.cumsum(seg_len)))
    nearest = _nearest_vertices(path, points, chunk)
    best_along = np.zeros(len(points))
    best_cross = np.full(len(points), np.inf)
    for offset in (-1, 0):  # the segment ending at the vertex and the one starting there
        k = np.clip(nearest + offset, 0, len(d) - 1)
        rel = points - path[k]
        u = np.clip((rel[:, 0] * d[k, 0] + rel[:, 1] * d[k, 1]) / (seg_len[k] ** 2), 0.0, 1.0)
        fx, fy = rel[:, 0] - u * d[k, 0], rel[:, 1] - u * d[k, 1]
        dist = np.hypot(fx, fy)
        side = d[k, 0] * rel[:, 1] - d[k, 1] * rel[:, 0]
        better = dist < np.abs(best_cross)
        best_cross = np.where(better, np.copysign(dist, side), best_cross)
        best_along = np.where(better, arc[k] + u * seg_len[k], best_along)
    return best_along, best_cross


@dataclass(frozen=True)
class TrackingMetrics:
    """The indices docs/CONTROL_LAW.md section 10 defines for one run.

    Position indices sum x and y (IAE = int |x_e| + |y_e| dt ...) [m s, m^2 s, m s^2]; heading
    indices [rad s, rad^2 s, rad s^2]; settling times [s] (None: not settled by the end);
    peaks [m/s, rad/s]; chattering as total variation per second [m/s^2, rad/s^2]; cross-track
    RMS and max |.| [m] against the reference path when it was given; peak |s1|..|s3| after the
    start-up transient (the steady band of section 6, e.g. |s3| <= M / k42) when it was given.
    """

    iae_position: float
    ise_position: float
    itae_position: float
    iae_heading: float
    ise_heading: float
    itae_heading: float
    settling_x: float | None
    settling_y: float | None
    settling_theta: float | None
    settling_s1: float | None
    settling_s2: float | None
    settling_s3: float | None
    peak_v: float
    peak_w: float
    chatter_v: float
    chatter_w: float
    cross_track_rms: float | None = None
    cross_track_max: float | None = None
    peak_s1_after: float | None = None
    peak_s2_after: float | None = None
    peak_s3_after: float | None = None

    def as_dict(self) -> dict[str, float | None]:
        return asdict(self)


def heading_to_path(path: np.ndarray, xy: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """The heading error [rad] of poses (``xy`` (n, 2) [m], ``theta`` (n,) [rad]) against the
    direction of the polyline ``path`` at each position's foot point, wrapped to [-pi, pi)."""
    path = np.asarray(path, dtype=float)
    along, _ = project_onto_path(path, xy)
    d = np.diff(path, axis=0)
    arc = np.concatenate(([0.0], np.cumsum(np.hypot(d[:, 0], d[:, 1]))))
    tangent = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
    tangent = np.concatenate((tangent, tangent[-1:]))  # the last vertex keeps the last segment's
    err: np.ndarray = np.remainder(theta - np.interp(along, arc, tangent) + np.pi, 2 * np.pi) - np.pi
    return err


def tracking_metrics(
    t: ArrayLike,
    x_e: ArrayLike,
    y_e: ArrayLike,
    theta_e: ArrayLike,
    s1: ArrayLike,
    s2: ArrayLike,
    s3: ArrayLike,
    v: ArrayLike,
    w: ArrayLike,
    *,
    position_tolerance: float = 0.01,
    heading_tolerance: float = 0.01,
    surface_tolerance: float = 0.01,
    cross_track: ArrayLike | None = None,
    surfaces: bool = True,
    transient: float | None = None,
) -> TrackingMetrics:
    """All of :class:`TrackingMetrics` from the sampled signals of one run.

    ``surfaces=False`` (a tracker without sliding surfaces, e.g. pure pursuit) reports no
    settling times or peaks for s1-s3; ``transient`` [s] after the first sample starts the window
    of the ``peak_s*_after`` figures."""
    x_e, y_e = np.asarray(x_e, dtype=float), np.asarray(y_e, dtype=float)
    pos = np.abs(x_e) + np.abs(y_e)
    ct_rms = ct_max = None
    if cross_track is not None:
        ct = np.asarray(cross_track, dtype=float)
        ct_rms = float(math.sqrt(np.mean(ct * ct)))
        ct_max = float(np.max(np.abs(ct)))
    peaks: list[float | None] = [None, None, None]
    if surfaces and transient is not None:
        tt = np.asarray(t, dtype=float)
        after = tt >= tt[0] + transient
        if np.any(after):
            peaks = [float(np.max(np.abs(np.asarray(s, dtype=float)[after]))) for s in (s1, s2, s3)]
    return TrackingMetrics(
        iae_position=iae(t, pos),
        ise_position=ise(t, x_e) + ise(t, y_e),
        itae_position=itae(t, pos),
        iae_heading=iae(t, theta_e),
        ise_heading=ise(t, theta_e),
        itae_heading=itae(t, theta_e),
        settling_x=settling_time(t, x_e, position_tolerance),
        settling_y=settling_time(t, y_e, position_tolerance),
        settling_theta=settling_time(t, theta_e, heading_tolerance),
        settling_s1=settling_time(t, s1, surface_tolerance) if surfaces else None,
        settling_s2=settling_time(t, s2, surface_tolerance) if surfaces else None,
        settling_s3=settling_time(t, s3, surface_tolerance) if surfaces else None,
        peak_v=float(np.max(np.abs(v))),
        peak_w=float(np.max(np.abs(w))),
        chatter_v=variation_rate(t, v),
        chatter_w=variation_rate(t, w),
        cross_track_rms=ct_rms,
        cross_track_max=ct_max,
        peak_s1_after=peaks[0],
        peak_s2_after=peaks[1],
        peak_s3_after=peaks[2],
    )

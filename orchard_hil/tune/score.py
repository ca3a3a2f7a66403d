"""Scoring of one closed-loop run and of a trial's runs. Pure: arrays in, numbers out.

Figures of a run, taken from ``transient`` seconds after tracking starts, while tracking:

- cross-track RMS and max [m]: the emulator's *true* pose against the reference path (as
  ``emulate --check`` judges a run), not the host's estimate;
- heading RMS [rad]: the controller's theta_e (Eq. 10);
- chattering [rad/s^2]: total variation of the sent w per second (docs/CONTROL_LAW.md section 10);
- at limit [-]: the fraction of ticks at which the ``[limits]`` stage cut the law's command.

A run fails (and with it the trial) when the supervisor ended in FAULT, when the robot came
farther than ``max_cross_track`` from the path, when tracking never started or the trajectory was
not finished, or when the heading surface broke the steady-state bound of Eq. (45-47),
|s3| <= M / k42, under a disturbance of amplitude M.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np

from orchard_hil.metrics import project_onto_path, variation_rate
from orchard_hil.tune.config import Weights

#: figures averaged over a trial's runs, in report order
FIGURES = ("cross_track_rms", "cross_track_max", "heading_rms", "chattering", "at_limit")


@dataclass(frozen=True)
class RunSamples:
    """What one run hands to the scorer: per-tick arrays while tracking, after the transient."""

    t: np.ndarray  # [s]
    xy: np.ndarray  # (N, 2) [m] true position
    theta_e: np.ndarray  # [rad]
    w: np.ndarray  # [rad/s] sent
    limited: np.ndarray  # bool: the limits stage changed the command
    s3: np.ndarray  # [-] heading surface
    disturbed: np.ndarray  # bool: the emulator's d(t) acts
    path: np.ndarray  # (M, 2) [m] reference path
    end_state: str  # the supervisor's final state
    end_reason: str
    finished: bool  # the trajectory's end was reached


@dataclass(frozen=True)
class RunFigures:
    cross_track_rms: float  # [m]
    cross_track_max: float  # [m]
    heading_rms: float  # [rad]
    chattering: float  # [rad/s^2]
    at_limit: float  # [-]
    s3_peak_disturbed: float  # [-] max |s3| while d(t) acts (0: no disturbance)
    failed: str  # why the run failed, '' when it did not

    def as_dict(self) -> dict[str, float | str]:
        return asdict(self)


def score_run(
    s: RunSamples, *, max_cross_track: float, disturbance: float = 0.0, k42: float | None = None
) -> RunFigures:
    """The figures of one run; ``disturbance`` [rad/s] is M of Eq. (12), ``k42`` the heading channel's
    gain of Eq. (26) (None: no Eq. (45-47) bound to hold, e.g. another reaching law)."""
    if len(s.t) < 2:
        reason = s.end_reason if s.end_state == "fault" else "tracking never started"
        return RunFigures(math.inf, math.inf, math.inf, math.inf, 1.0, 0.0, f"no tracking: {reason}")
    d = np.abs(project_onto_path(s.path, s.xy)[1])
    rms = float(np.sqrt(np.mean(d * d)))
    peak = float(d.max())
    heading = float(np.sqrt(np.mean(s.theta_e * s.theta_e)))
    chatter = variation_rate(s.t, s.w)
    at_limit = float(np.mean(s.limited))
    s3_peak = float(np.max(np.abs(s.s3[s.disturbed]), initial=0.0))
    failed = ""
    if s.end_state == "fault":
        failed = f"fault: {s.end_reason}"
    elif not all(map(math.isfinite, (rms, heading, chatter))):
        failed = "non-finite figures"
    elif peak > max_cross_track:
        failed = f"left the path: {peak:.3g} m > {max_cross_track:g} m"
    elif not s.finished:
        failed = f"trajectory not finished ({s.end_reason})"
    elif disturbance > 0 and k42 is not None and s3_peak > disturbance / k42:
        failed = f"Eq. (45-47) bound broken: |s3| {s3_peak:.3g} > M / k42 = {disturbance / k42:.3g}"
    return RunFigures(rms, peak, heading, chatter, at_limit, s3_peak, failed)


def run_objective(f: RunFigures, w: Weights) -> float:
    """The weighted sum of one run's figures [m]."""
    return (
        w.cross_track * f.cross_track_rms
        + w.heading * f.heading_rms
        + w.chattering * f.chattering
        + w.at_limit * f.at_limit
    )


def mean_figures(runs: Sequence[RunFigures]) -> dict[str, float]:
    """Each of :data:`FIGURES` averaged over ``runs`` (cross_track_max: the largest)."""
    out = {name: float(np.mean([getattr(r, name) for r in runs])) for name in FIGURES}
    out["cross_track_max"] = max(r.cross_track_max for r in runs)
    return out


def pareto_front(points: Sequence[tuple[float, float]]) -> list[int]:
    """Indices of the points no other point dominates (both coordinates minimised)."""
    front = []
    for i, (a, b) in enumerate(points):
        dominated = any((c <= a and d <= b) and (c < a or d < b) for j, (c, d) in enumerate(points) if j != i)
        if not dominated:
            front.append(i)
    return front

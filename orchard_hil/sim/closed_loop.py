"""The closed loop on a simulated clock: controller at its rate, command held, RK4 plant.

Tick k is at t_k = k h (h = 1 / rate, computed from k, never accumulated). At each tick the
controller sees the plant's true pose and the reference at t_k; the command is then held over
n = ceil(h / plant_step) equal RK4 steps. Deterministic: the same inputs give the same numbers
to the last digit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from orchard_hil.control.angles import wrap
from orchard_hil.control.types import Controller, ControlOutput, Diagnostics, Pose
from orchard_hil.errors import OrchardHilError
from orchard_hil.metrics import TrackingMetrics, project_onto_path, tracking_metrics
from orchard_hil.sim.plant import rk4_unicycle
from orchard_hil.trajectory.base import ReferenceSample, Trajectory


class SimulationError(OrchardHilError):
    """The closed loop cannot continue, e.g. the controller produced a non-finite command."""


@dataclass(frozen=True)
class SimRun:
    """The sampled signals of one run, one entry per controller tick.

    t [s]; x, y [m], theta [rad]: true pose at the tick; ref_*: the reference; v [m/s], w [rad/s]:
    the command issued at the tick; diag: each :class:`Diagnostics` field as an array;
    disturbance [rad/s]: d(t_k).
    """

    controller: str
    rate: float
    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    theta: np.ndarray
    ref_x: np.ndarray
    ref_y: np.ndarray
    ref_theta: np.ndarray
    ref_vx: np.ndarray
    ref_vy: np.ndarray
    v: np.ndarray
    w: np.ndarray
    diag: dict[str, np.ndarray]
    disturbance: np.ndarray
    has_surfaces: bool = True

    def path_errors(self, path: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(cross_track, along_track) [m] of each tick against the reference ``path`` (N, 2):
        signed distance (left positive) and arc length of the robot ahead of the reference point."""
        along, cross = project_onto_path(path, np.column_stack((self.x, self.y)))
        along_ref, _ = project_onto_path(path, np.column_stack((self.ref_x, self.ref_y)))
        return cross, along - along_ref

    def metrics(
        self,
        cross_track: np.ndarray | None = None,
        *,
        position_tolerance: float = 0.01,
        heading_tolerance: float = 0.01,
        surface_tolerance: float = 0.01,
        transient: float | None = None,
    ) -> TrackingMetrics:
        """docs/CONTROL_LAW.md section 10 indices (cross-track figures when ``cross_track`` is given)."""
        d = self.diag
        return tracking_metrics(
            self.t,
            d["x_e"],
            d["y_e"],
            d["theta_e"],
            d["s1"],
            d["s2"],
            d["s3"],
            self.v,
            self.w,
            position_tolerance=position_tolerance,
            heading_tolerance=heading_tolerance,
            surface_tolerance=surface_tolerance,
            cross_track=cross_track,
            surfaces=self.has_surfaces,
            transient=transient,
        )


def simulate(
    controller: Controller,
    trajectory: Trajectory,
    *,
    rate: float,
    duration: float,
    initial_pose: tuple[float, float, float] = (0.0, 0.0, 0.0),
    plant_step: float = 0.001,
    disturbance=None,
) -> SimRun:
    """Run ``controller`` against ``trajectory`` for ``duration`` [s] at ``rate`` [Hz].

    ``disturbance``: d(t) [rad/s] added to theta' (Eq. 12), or None."""
    h = 1.0 / rate
    n_sub = max(1, math.ceil(h / plant_step - 1e-9))
    hp = h / n_sub
    n_ticks = int(math.floor(duration * rate + 1e-9)) + 1
    d = disturbance
    x, y, th = (float(v) for v in initial_pose)
    th = wrap(th)
    controller.reset()
    poses: list[Pose] = []
    refs: list[ReferenceSample] = []
    outs: list[ControlOutput] = []
    sample, step, isfinite = trajectory.sample, controller.step, math.isfinite
    last = n_ticks - 1
    for k in range(n_ticks):
        t = k * h
        ref = sample(t)
        pose = Pose(x, y, th)
        out = step(pose, ref, h)
        v, w = out.v, out.w
        if not (isfinite(v) and isfinite(w)):
            raise SimulationError(f"{controller.name}: non-finite command (v={v}, w={w}) at t={t:.3f} s")
        poses.append(pose)
        refs.append(ref)
        outs.append(out)
        if k == last:
            break
        for j in range(n_sub):
            x, y, th = rk4_unicycle(x, y, th, v, w, t + j * hp, hp, d)
        th = wrap(th)
    arr = np.array
    t_all = np.arange(n_ticks) * h
    diags = [o.diagnostics for o in outs]
    return SimRun(
        controller=controller.name,
        rate=rate,
        t=t_all,
        x=arr([p.x for p in poses]),
        y=arr([p.y for p in poses]),
        theta=arr([p.theta for p in poses]),
        ref_x=arr([r.x for r in refs]),
        ref_y=arr([r.y for r in refs]),
        ref_theta=arr([r.theta for r in refs]),
        ref_vx=arr([r.vx for r in refs]),
        ref_vy=arr([r.vy for r in refs]),
        v=arr([o.v for o in outs]),
        w=arr([o.w for o in outs]),
        diag={f.name: arr([getattr(g, f.name) for g in diags]) for f in fields(Diagnostics)},
        disturbance=arr([d(t) for t in t_all.tolist()]) if d is not None else np.zeros(n_ticks),
        has_surfaces=getattr(controller, "has_surfaces", True),
    )

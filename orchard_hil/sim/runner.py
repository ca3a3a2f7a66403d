"""Run a scenario: build the trajectory and controller(s), close the loop, score the result."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from orchard_hil.control.config import ControllerConfig, ReachingKind, SurfaceKind
from orchard_hil.control.factory import make_controller
from orchard_hil.metrics import TrackingMetrics
from orchard_hil.sim.closed_loop import SimRun, simulate
from orchard_hil.sim.scenario import Scenario
from orchard_hil.trajectory.base import Trajectory
from orchard_hil.trajectory.config import make_trajectory

#: the ``--compare`` sets: the four reaching laws on TVITSM, the four surfaces with Improved DPRL;
#: both with the pure pursuit baseline
COMPARISONS = ("reaching-laws", "surfaces")


@dataclass(frozen=True)
class RunResult:
    """One controller on one scenario: the signals, the path errors and the metrics."""

    run: SimRun
    metrics: TrackingMetrics
    cross_track: np.ndarray  # [m] per tick
    along_track: np.ndarray  # [m] per tick
    path: np.ndarray  # (N, 2) reference path points [m]


def comparison_configs(base: ControllerConfig, comparison: str) -> list[ControllerConfig]:
    """The controller configs of a ``--compare`` set, each a variant of ``base``'s gains."""
    sliding = replace(base, kind="sliding_mode")
    if comparison == "reaching-laws":
        configs = [replace(sliding, surface=SurfaceKind.TVITSM, reaching_law=law) for law in ReachingKind]
    elif comparison == "surfaces":
        configs = [replace(sliding, reaching_law=ReachingKind.IMPROVED_DPRL, surface=s) for s in SurfaceKind]
    else:
        raise ValueError(f"unknown comparison {comparison!r} (known: {', '.join(COMPARISONS)})")
    return configs + [replace(base, kind="pure_pursuit")]


def horizon(scenario: Scenario, trajectory: Trajectory) -> float:
    """The simulated horizon [s]: ``[simulate].duration`` or the trajectory's own."""
    return scenario.simulate.duration if scenario.simulate.duration is not None else trajectory.duration


def run_controller(
    scenario: Scenario, controller: ControllerConfig, trajectory: Trajectory | None = None
) -> RunResult:
    """Simulate ``controller`` on ``scenario`` and score it (deterministic)."""
    sim = scenario.simulate
    traj = trajectory if trajectory is not None else make_trajectory(scenario.trajectory, scenario.base_dir)
    path = traj.path_points(sim.cross_track_step)
    ctrl = make_controller(
        controller,
        traj.path_points(controller.pure_pursuit.path_step) if controller.kind == "pure_pursuit" else None,
    )
    run = simulate(
        ctrl,
        traj,
        rate=sim.rate,
        duration=horizon(scenario, traj),
        initial_pose=sim.initial_pose,
        plant_step=sim.plant_step,
        disturbance=sim.disturbance.function(),
    )
    cross, along = run.path_errors(path)
    metrics = run.metrics(
        cross,
        position_tolerance=sim.position_tolerance,
        heading_tolerance=sim.heading_tolerance,
        surface_tolerance=sim.surface_tolerance,
        transient=sim.transient,
    )
    return RunResult(run, metrics, cross, along, path)

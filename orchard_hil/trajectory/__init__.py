"""Reference trajectories: the paper's sine (Eq. 48), the section 3.2 bypass path, waypoint files."""

from orchard_hil.trajectory.base import ReferenceSample, Trajectory
from orchard_hil.trajectory.bypass import bypass
from orchard_hil.trajectory.config import TrajectoryConfig, load_trajectory_config, make_trajectory
from orchard_hil.trajectory.path_trajectory import PathTrajectory
from orchard_hil.trajectory.sine import paper_sine
from orchard_hil.trajectory.waypoints import TrajectoryError, from_waypoint_file

__all__ = [
    "PathTrajectory",
    "ReferenceSample",
    "Trajectory",
    "TrajectoryConfig",
    "TrajectoryError",
    "bypass",
    "from_waypoint_file",
    "load_trajectory_config",
    "make_trajectory",
    "paper_sine",
]

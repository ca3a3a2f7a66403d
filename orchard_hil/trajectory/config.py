"""The ``[trajectory]`` table: which reference to follow and its parameters."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from orchard_hil.trajectory.base import Trajectory
from orchard_hil.trajectory.bypass import bypass
from orchard_hil.trajectory.sine import paper_sine
from orchard_hil.trajectory.waypoints import from_waypoint_file
from protocols.configfile import ConfigError, from_dict, non_negative, positive, section, spec


@dataclass(frozen=True)
class BypassConfig:
    """Section 3.2's serpentine (docs/CONTROL_LAW.md section 9)."""

    start: tuple[float, float] = spec((2.0, 2.0), unit="m", doc="first row's start (x, y)")
    rows: int = spec(8, check=lambda n: n >= 1, rule=">= 1")
    row_length: float = positive("m", 20.0)
    row_spacing: float = positive("m", 2.0, "distance between rows; the turns are semicircles of half of it")
    speed: float = positive("m/s", 1.0)
    acceleration: float = non_negative("m/s^2", 0.0, "0: full speed from the start")


@dataclass(frozen=True)
class WaypointConfig:
    """A CSV waypoint file (x,y in local metres, or lat,lon[,alt])."""

    file: Path | None = None
    speed: float = positive("m/s", 0.5)
    corner_radius: float = positive("m", 1.0)
    acceleration: float = non_negative("m/s^2", 0.0, "0: full speed from the start")
    datum: tuple[float, float, float] | None = spec(
        None, unit="deg, deg, m", doc="lat, lon, alt of the local frame; default: first waypoint"
    )


@dataclass(frozen=True)
class TrajectoryConfig:
    """The ``[trajectory]`` table."""

    kind: Literal["paper_sine", "bypass", "waypoints"] = "paper_sine"
    duration: float | None = spec(
        None,
        unit="s",
        check=lambda v: v is None or v > 0,
        rule="> 0",
        doc="paper_sine: its horizon (default 20 s); paths: their natural end",
    )
    bypass: BypassConfig = field(default_factory=BypassConfig)
    waypoints: WaypointConfig = field(default_factory=WaypointConfig)

    def __post_init__(self) -> None:
        if self.kind == "waypoints" and self.waypoints.file is None:
            raise ConfigError("waypoints.file: required when kind = 'waypoints'")


def load_trajectory_config(data: dict[str, Any]) -> TrajectoryConfig:
    """The ``[trajectory]`` table of a loaded scenario file."""
    return from_dict(TrajectoryConfig, section(data, "trajectory"), "trajectory")


def make_trajectory(config: TrajectoryConfig, base_dir: str | Path | None = None) -> Trajectory:
    """The trajectory ``config`` describes; a relative waypoint file is found from ``base_dir``."""
    if config.kind == "paper_sine":
        return paper_sine(config.duration or 20.0)
    if config.kind == "bypass":
        b = config.bypass
        return bypass(b.start, b.rows, b.row_length, b.row_spacing, b.speed, b.acceleration)
    w = config.waypoints
    assert w.file is not None
    file = w.file if w.file.is_absolute() or base_dir is None else Path(base_dir) / w.file
    return from_waypoint_file(file, w.speed, w.corner_radius, w.acceleration, w.datum)

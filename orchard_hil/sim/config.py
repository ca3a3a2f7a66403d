"""The ``[simulate]`` table: controller rate, plant step, horizon, initial pose, disturbance."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from orchard_hil.sim.plant import SineDisturbance
from protocols.configfile import ConfigError, closed_interval, from_dict, positive, section, spec


@dataclass(frozen=True)
class DisturbanceConfig:
    """The heading disturbance d(t) of Eq. (12), off unless enabled (the bypass run enables it)."""

    enabled: bool = False
    amplitude: float = spec(0.5, unit="rad/s", doc="M, the bound on |d|")
    frequency: float = positive("Hz", 1.0)
    start: float = spec(35.0, unit="s")
    end: float = spec(45.0, unit="s")

    def __post_init__(self) -> None:
        if self.end < self.start:
            raise ConfigError(f"end: must be >= start [s], got {self.end} < {self.start}")

    def function(self) -> SineDisturbance | None:
        return SineDisturbance(self.amplitude, self.frequency, self.start, self.end) if self.enabled else None


@dataclass(frozen=True)
class SimulateConfig:
    """The ``[simulate]`` table."""

    rate: float = closed_interval(
        1.0, 100_000.0, "Hz", 100.0, "controller rate; the command is held between ticks"
    )
    plant_step: float = spec(
        0.001,
        unit="s",
        check=lambda h: 0 < h <= 0.001,
        rule="in (0, 0.001]",
        doc="RK4 step upper bound; the controller period is split into equal steps",
    )
    duration: float | None = spec(
        None,
        unit="s",
        check=lambda v: v is None or v > 0,
        rule="> 0",
        doc="horizon; default: the trajectory's duration",
    )
    initial_pose: tuple[float, float, float] = spec((0.0, 0.0, 0.0), unit="m, m, rad")
    disturbance: DisturbanceConfig = field(default_factory=DisturbanceConfig)
    position_tolerance: float = positive("m", 0.01, "settling band of x_e, y_e")
    heading_tolerance: float = positive("rad", 0.01, "settling band of theta_e")
    surface_tolerance: float = positive("", 0.01, "settling band of s1, s2, s3")
    transient: float = spec(
        5.0,
        unit="s",
        check=lambda v: v >= 0,
        rule=">= 0",
        doc="start of the window of the peak |s1|..|s3| figures",
    )
    output_dir: Path = spec(Path("logs"), doc="where the MCAP of each run is written")
    cross_track_step: float = positive(
        "m", 0.05, "spacing of the reference path points for cross-track error"
    )


def load_simulate_config(data: dict[str, Any]) -> SimulateConfig:
    """The ``[simulate]`` table of a loaded scenario file."""
    return from_dict(SimulateConfig, section(data, "simulate"), "simulate")

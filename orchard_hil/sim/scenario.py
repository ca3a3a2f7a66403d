"""A simulation scenario: the ``[controller]``, ``[trajectory]`` and ``[simulate]`` tables of one
TOML file (other tables in the same file belong to other parts and are not read here)."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from orchard_hil.control.config import ControllerConfig, load_controller_config
from orchard_hil.sim.config import SimulateConfig, load_simulate_config
from orchard_hil.trajectory.config import TrajectoryConfig, load_trajectory_config
from protocols.configfile import load_toml, to_dict


@dataclass(frozen=True)
class Scenario:
    """What ``orchard-hil simulate`` runs. ``base_dir`` resolves relative files (waypoints)."""

    name: str = "default"
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    trajectory: TrajectoryConfig = field(default_factory=TrajectoryConfig)
    simulate: SimulateConfig = field(default_factory=SimulateConfig)
    base_dir: Path | None = None

    def with_overrides(self, *, rate: float | None = None, duration: float | None = None) -> Scenario:
        """This scenario with the controller rate [Hz] and/or horizon [s] replaced (validated)."""
        sim = to_dict(self.simulate)
        if rate is not None:
            sim["rate"] = rate
        if duration is not None:
            sim["duration"] = duration
        from protocols.configfile import from_dict

        return replace(self, simulate=from_dict(SimulateConfig, sim, "simulate"))

    def resolved(self) -> dict[str, Any]:
        """The resolved tables as plain values (for the session log's metadata)."""
        return {
            "controller": to_dict(self.controller),
            "trajectory": to_dict(self.trajectory),
            "simulate": to_dict(self.simulate),
        }


def scenario_from_dict(data: dict[str, Any], name: str = "default", base_dir: Path | None = None) -> Scenario:
    """A Scenario from the tables of a loaded file."""
    return Scenario(
        name, load_controller_config(data), load_trajectory_config(data), load_simulate_config(data), base_dir
    )


def load_scenario(path: str | Path) -> Scenario:
    """Read the scenario file ``path``; errors are one-line :class:`ConfigError`."""
    p = Path(path)
    return scenario_from_dict(load_toml(p), p.stem, p.parent)

"""The closed-loop simulation on a simulated clock: controller at its rate, RK4 unicycle plant."""

from orchard_hil.sim.closed_loop import SimRun, SimulationError, simulate
from orchard_hil.sim.config import SimulateConfig
from orchard_hil.sim.runner import COMPARISONS, RunResult, comparison_configs, run_controller
from orchard_hil.sim.scenario import Scenario, load_scenario, scenario_from_dict

__all__ = [
    "COMPARISONS",
    "RunResult",
    "Scenario",
    "SimRun",
    "SimulateConfig",
    "SimulationError",
    "comparison_configs",
    "load_scenario",
    "run_controller",
    "scenario_from_dict",
    "simulate",
]

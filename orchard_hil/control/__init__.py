"""The trajectory trackers: the dual-loop sliding-mode controller of docs/CONTROL_LAW.md and a
regulated pure pursuit baseline, both pure (numbers in, numbers out).

>>> from orchard_hil.control import ControllerConfig, make_controller
>>> make_controller(ControllerConfig()).name
'Improved DPRL-TVITSMC'
"""

from orchard_hil.control.angles import wrap
from orchard_hil.control.config import (
    ControllerConfig,
    ReachingKind,
    SurfaceKind,
    controller_names,
    load_controller_config,
)
from orchard_hil.control.factory import make_controller
from orchard_hil.control.types import Controller, ControlOutput, Diagnostics, Pose

__all__ = [
    "ControlOutput",
    "Controller",
    "ControllerConfig",
    "Diagnostics",
    "Pose",
    "ReachingKind",
    "SurfaceKind",
    "controller_names",
    "load_controller_config",
    "make_controller",
    "wrap",
]

"""The product's one closed-loop runner and what is built on it (the what-if re-run, the tuner).

Offline only: this package imports the emulator; ``orchard-hil run`` never imports it.
"""

from orchard_hil.twin.runner import (
    ClosedLoopRun,
    RunOptions,
    SimChassis,
    TruthPose,
    TwinError,
    closed_loop,
    load,
    with_seed,
)

__all__ = [
    "ClosedLoopRun",
    "RunOptions",
    "SimChassis",
    "TruthPose",
    "TwinError",
    "closed_loop",
    "load",
    "with_seed",
]

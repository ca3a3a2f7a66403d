"""The product's one closed-loop runner and what is built on it (the what-if re-run, the tuner).

Offline only: the runner imports the emulator; ``orchard-hil run`` never imports it. The names below
load ``orchard_hil.twin.runner`` on first use, so ``orchard_hil.twin.config`` (the ``[twin]`` table of
the host config) can be imported without the emulator.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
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


def __getattr__(name: str) -> Any:
    if name in __all__:
        return getattr(importlib.import_module("orchard_hil.twin.runner"), name)
    raise AttributeError(f"module 'orchard_hil.twin' has no attribute {name!r}")

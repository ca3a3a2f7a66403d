"""Mutation fuzzing of every decoder and parser of the host's inputs (``python3 -m fuzz --help``).

One module per target (:mod:`fuzz.nmea`, :mod:`fuzz.config`, :mod:`fuzz.trajectory`,
:mod:`fuzz.mcap`), each a :class:`~fuzz.core.Target`; :mod:`fuzz.protocol` fuzzes the serial frame
decoder and the CAN codec; :mod:`fuzz.core` holds the interface, the oracles' :class:`Violation`,
mutation, shrinking and :func:`run_target`; ``__main__`` is the command. The in-suite versions are
tests/hardening/test_fuzz_inputs.py and tests/hardening/test_regressions.py.
"""

from fuzz.config import ConfigTarget, key_paths, toml_document, typed
from fuzz.core import REPO, FuzzResult, Target, Violation, run_target
from fuzz.mcap import McapTarget, mcap_regions, write_session
from fuzz.nmea import (
    KNOWN_SENTENCES,
    NMEA_DIR,
    NMEA_VALUES,
    NmeaTarget,
    check_observation,
    drop_t,
    nmea_checksum_ok,
    with_checksum,
)
from fuzz.protocol import run_protocol
from fuzz.trajectory import TrajectoryTarget

#: the decoders in the order ``python3 -m fuzz`` runs them (and the index of their random streams)
ORDER = ["serial", "can", "nmea", "config", "trajectory", "mcap"]

__all__ = [
    "KNOWN_SENTENCES",
    "NMEA_DIR",
    "NMEA_VALUES",
    "ORDER",
    "REPO",
    "ConfigTarget",
    "FuzzResult",
    "McapTarget",
    "NmeaTarget",
    "Target",
    "TrajectoryTarget",
    "Violation",
    "check_observation",
    "drop_t",
    "key_paths",
    "mcap_regions",
    "nmea_checksum_ok",
    "run_protocol",
    "run_target",
    "toml_document",
    "typed",
    "with_checksum",
    "write_session",
]

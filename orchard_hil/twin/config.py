"""``[twin]``: how ``orchard-hil replay --what-if`` re-simulates a session on its chassis model.

Read from the config given with ``--what-if`` (the host ignores the table; ``orchard-hil run`` only
carries it into the session log's resolved config). Importing this module imports no emulator code.
"""

from __future__ import annotations

from dataclasses import dataclass

from protocols.configfile import closed_interval, non_negative, positive, spec


@dataclass(frozen=True)
class TwinConfig:
    """``[twin]``: the closed-loop what-if re-run of a logged session."""

    seeds: int = spec(
        3,
        unit="-",
        check=lambda n: 1 <= n <= 100,
        rule="in [1, 100]",
        doc="noise realisations per twin column; each figure is their median",
    )
    residual: bool = spec(
        True, doc="put the session's yaw-rate residual (what the chassis model does not explain) back in time"
    )
    residual_cutoff: float = closed_interval(
        0.1,
        20.0,
        "Hz",
        5.0,
        "low-pass corner of the residual put back; above it the residual is sensor noise",
    )
    speed_residual: bool = spec(
        True,
        doc="put the session's speed residual (the receiver's speed over ground less the wheels' mean) "
        "back in time beside the yaw-rate one",
    )
    speed_residual_cutoff: float = closed_interval(
        0.05,
        20.0,
        "Hz",
        1.0,
        "low-pass corner of the speed residual put back (below the receiver's Nyquist rate)",
    )
    command_delay: int = spec(
        0,
        unit="tick",
        check=lambda n: 0 <= n <= 10,
        rule="in [0, 10]",
        doc="ticks from a command to the chassis (0: at once, as a serial or CAN link within 1 ms)",
    )
    host_timing: bool = spec(
        True,
        doc="the twin's host ticks when the session's did (its wake-ups, stalls and skipped ticks, "
        "from /tick/inputs); past the session's last tick at the nominal rate",
    )
    measure_link: bool = spec(
        True,
        doc="with --chassis: add the link's own delay to the chassis table's (the host-seen delay "
        "identify measures on the session, less the table's latencies and dead time); an "
        "identified chassis holds it already",
    )
    margin: float = positive("s", 5.0, "simulated time beyond the logged session's length, at most")
    min_tracking: float = non_negative(
        "s", 2.0, "a session tracked for less than this (after the [check] transient) cannot be twinned"
    )

"""The ``[controller]`` table: surface and reaching law by name, gains with the paper's defaults.

Defaults are docs/CONTROL_LAW.md section 8 (the paper's section 3.1 and Tables 1-4). Per-channel values
are lists of three, in the order (x, y, theta), i.e. (s1, s2, s3). Every condition docs/CONTROL_LAW.md
states (k > 0, 0 < lam < 1, 0 < a < 1, b > 0, B > 0, phi > 0, R > 0 ...) is checked on load and a
violation is reported as ``controller.<table>.<key>: must be ...``.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field
from typing import Any, Literal

from orchard_hil.control.delay import DelayConfig
from protocols.configfile import ConfigError, check_fields, from_dict, open_interval, positive, section, spec

Triple = tuple[float, float, float]


def _positive_or_none(v: Any) -> bool:
    return v is None or (math.isfinite(v) and v > 0)


class SurfaceKind(enum.Enum):
    """The sliding surfaces of docs/CONTROL_LAW.md section 5 (TVITSM, and Table 7's comparisons)."""

    TVITSM = "tvitsm"
    SMC = "smc"
    ISMC = "ismc"
    ITSMC = "itsmc"


class ReachingKind(enum.Enum):
    """The reaching laws of docs/CONTROL_LAW.md section 6 (Eq. 23-26)."""

    ERL = "erl"
    PRL = "prl"
    DPRL = "dprl"
    IMPROVED_DPRL = "improved_dprl"


#: The paper's names: "<law>-<surface>C", e.g. "Improved DPRL-TVITSMC".
SURFACE_NAMES = {
    SurfaceKind.TVITSM: "TVITSMC",
    SurfaceKind.SMC: "SMC",
    SurfaceKind.ISMC: "ISMC",
    SurfaceKind.ITSMC: "ITSMC",
}
REACHING_NAMES = {
    ReachingKind.ERL: "ERL",
    ReachingKind.PRL: "PRL",
    ReachingKind.DPRL: "DPRL",
    ReachingKind.IMPROVED_DPRL: "Improved DPRL",
}
PURE_PURSUIT_NAME = "Pure pursuit (RPP)"


@dataclass(frozen=True)
class ChannelGains:
    """Surface parameters per channel (x, y, theta): Eq. (15, 16, 20, 21)."""

    k: Triple = positive("1/s", (3.0, 3.0, 3.0), "surface gains k1, k2, k3")
    xi: Triple = positive("m, m, rad", (1.6, 1.6, math.pi / 36), "exponent switch points xi1, xi2, xi3")
    eps: Triple = positive("", (0.1, 0.1, 2.0), "exponent shape eps1, eps2, eps3")
    lam: Triple = open_interval(0.0, 1.0, "", (0.4, 0.4, 0.4), "exponent depth: p(0) = 1 - lam")
    rho: Triple = positive("", (0.6, 0.6, 1.5), "exponent far from the origin: p -> rho")

    def __post_init__(self) -> None:
        check_fields(self)  # the same rules when built in code as when read from a file


@dataclass(frozen=True)
class ErlGains:
    """ERL, Table 1 (Eq. 23)."""

    k11: Triple = positive("", (0.2, 0.2, 1.0))
    k12: Triple = positive("1/s", (0.2, 0.2, 5.0))

    def __post_init__(self) -> None:
        check_fields(self)  # the same rules when built in code as when read from a file


@dataclass(frozen=True)
class PrlGains:
    """PRL, Table 2 (Eq. 24)."""

    k21: Triple = positive("", (0.3, 0.2, 1.5))
    a21: Triple = open_interval(0.0, 1.0, "", (0.5, 0.5, 0.5))

    def __post_init__(self) -> None:
        check_fields(self)  # the same rules when built in code as when read from a file


@dataclass(frozen=True)
class DprlGains:
    """DPRL, Table 3 (Eq. 25)."""

    k31: Triple = positive("", (0.2, 0.2, 2.0))
    k32: Triple = positive("", (0.2, 0.2, 2.0))
    a31: Triple = open_interval(0.0, 1.0, "", (0.1, 0.1, 0.2))
    b31: Triple = positive("", (1.1, 1.1, 1.2))

    def __post_init__(self) -> None:
        check_fields(self)  # the same rules when built in code as when read from a file


@dataclass(frozen=True)
class ImprovedDprlGains:
    """Improved DPRL, Table 4 (Eq. 26)."""

    k41: Triple = positive("", (0.2, 0.2, 1.0))
    k42: Triple = positive("1/s", (0.2, 0.2, 5.0))
    k43: Triple = positive("", (0.2, 0.2, 2.0))
    a41: Triple = open_interval(0.0, 1.0, "", (0.1, 0.1, 0.2))
    k44: Triple = positive("", (0.2, 0.2, 2.0))
    b41: Triple = positive("", (1.1, 1.1, 1.2))

    def __post_init__(self) -> None:
        check_fields(self)  # the same rules when built in code as when read from a file


@dataclass(frozen=True)
class PurePursuitConfig:
    """Regulated pure pursuit (Nav2 RPP style) baseline; Nav2's defaults where they apply.

    The desired speed is the reference's speed at the current time (the trajectory's schedule),
    plus ``schedule_gain`` times how far (along the path) the robot is behind the reference point.
    """

    lookahead_time: float = positive("s", 1.5, "lookahead distance = speed * lookahead_time, clamped")
    min_lookahead: float = positive("m", 0.3)
    max_lookahead: float = positive("m", 0.9)
    regulated_min_radius: float = positive("m", 0.9, "below this path radius the speed is scaled down")
    regulated_min_speed: float = positive("m/s", 0.25, "floor of the curvature-regulated speed")
    approach_distance: float = positive("m", 0.6, "slow down within this distance of the path's end")
    min_approach_speed: float = positive("m/s", 0.05)
    rotate_to_heading: bool = True
    rotate_min_angle: float = open_interval(
        0.0, math.pi, "rad", 0.785, "rotate in place above this angle to the path"
    )
    rotate_speed: float = positive("rad/s", 1.8)
    path_step: float = positive("m", 0.05, "spacing of the path points the tracker searches")
    search_distance: float = positive(
        "m",
        5.0,
        "path searched ahead of the last closest point (keeps "
        "progress monotonic where the path passes near itself)",
    )
    schedule_gain: float = spec(
        0.0,
        unit="1/s",
        check=lambda v: math.isfinite(v) and v >= 0,
        rule=">= 0",
        doc="0: Nav2's path-only RPP; > 0 adds gain * (arc lag behind the reference) "
        "to the desired speed, so it keeps to the trajectory's schedule",
    )

    def __post_init__(self) -> None:
        check_fields(self)
        if self.min_lookahead > self.max_lookahead:
            raise ConfigError(
                f"min_lookahead: must be <= max_lookahead [m], got {self.min_lookahead} > "
                f"{self.max_lookahead}"
            )


@dataclass(frozen=True)
class ControllerConfig:
    """The ``[controller]`` table (docs/CONTROL_LAW.md sections 3-8)."""

    kind: Literal["sliding_mode", "pure_pursuit"] = "sliding_mode"
    surface: SurfaceKind = SurfaceKind.TVITSM
    reaching_law: ReachingKind = ReachingKind.IMPROVED_DPRL
    phi: float = positive("m or rad", 0.1, "tanh(e / phi) smoothing of sgn in the TVITSM term")
    boundary_layer: float = positive("", 0.1, "B of the switching function, Eq. (22)")
    differentiator_r: float = positive("rad/s", 100.0, "R of the theta_d differentiator, Eq. (13)")
    differentiator_init: Literal["zero", "first_input"] = "zero"
    p_branch: Literal["minus", "plus"] = "minus"
    subtract_initial_error: tuple[bool, bool, bool] = (True, True, True)
    inner_integral: bool = True
    anti_windup: bool = spec(
        True,
        doc="hold s1, s2 (s3) while the limits stage cuts v (w): a deployment "
        "choice beyond the paper; no effect when no limit acts",
    )
    heading_hold_speed: float = spec(
        0.0,
        unit="m/s",
        check=lambda v: math.isfinite(v) and v >= 0,
        rule=">= 0",
        doc="below this |(u1, u2)| theta_d keeps its last value (Eq. 9 is "
        "undefined at rest); 0: never (the paper)",
    )
    rest_guard_speed: float = spec(
        0.0,
        unit="m/s",
        check=lambda v: math.isfinite(v) and v >= 0,
        rule=">= 0",
        doc="below this reference speed a theta_d more than pi/2 from the heading is "
        "not followed: theta_d held, v = max(0, (u1, u2) . heading) (no turn-round at "
        "the end of a row); 0: never (the paper)",
    )
    smc_gain: Triple | None = spec(
        None,
        unit="",
        check=_positive_or_none,
        rule="> 0",
        doc="k of the SMC surface s = k e per channel; default: channels.k",
    )
    itsmc_p: float = open_interval(0.0, 1.0, "", 5.0 / 7.0, "fixed exponent of the ITSMC surface")
    channels: ChannelGains = field(default_factory=ChannelGains)
    erl: ErlGains = field(default_factory=ErlGains)
    prl: PrlGains = field(default_factory=PrlGains)
    dprl: DprlGains = field(default_factory=DprlGains)
    improved_dprl: ImprovedDprlGains = field(default_factory=ImprovedDprlGains)
    pure_pursuit: PurePursuitConfig = field(default_factory=PurePursuitConfig)
    delay: DelayConfig = field(default_factory=DelayConfig)  # docs/CONTROL_LAW.md section 18

    def __post_init__(self) -> None:
        check_fields(self)  # the same rules when built in code as when read from a file

    @property
    def name(self) -> str:
        """The paper's name of this controller, e.g. ``"Improved DPRL-TVITSMC"``."""
        if self.kind == "pure_pursuit":
            return PURE_PURSUIT_NAME
        return f"{REACHING_NAMES[self.reaching_law]}-{SURFACE_NAMES[self.surface]}"

    def named(self, name: str) -> ControllerConfig:
        """This config with the controller chosen by its paper name (case-insensitive)."""
        from dataclasses import replace

        key = name.strip().lower()
        if key in (PURE_PURSUIT_NAME.lower(), "pure pursuit", "pure_pursuit", "rpp"):
            return replace(self, kind="pure_pursuit")
        for law, law_name in REACHING_NAMES.items():
            for surface, surface_name in SURFACE_NAMES.items():
                if key == f"{law_name}-{surface_name}".lower():
                    return replace(self, kind="sliding_mode", reaching_law=law, surface=surface)
        raise ConfigError(f"controller name: unknown {name!r} (known: {', '.join(controller_names())})")


def controller_names() -> list[str]:
    """Every controller name :meth:`ControllerConfig.named` accepts."""
    names = [f"{REACHING_NAMES[law]}-{SURFACE_NAMES[SurfaceKind.TVITSM]}" for law in ReachingKind]
    names += [
        f"{REACHING_NAMES[ReachingKind.IMPROVED_DPRL]}-{SURFACE_NAMES[s]}"
        for s in SurfaceKind
        if s is not SurfaceKind.TVITSM
    ]
    return names + [PURE_PURSUIT_NAME]


def load_controller_config(data: dict[str, Any]) -> ControllerConfig:
    """The ``[controller]`` table of a loaded scenario file (other tables are not read)."""
    return from_dict(ControllerConfig, section(data, "controller"), "controller")

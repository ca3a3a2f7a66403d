"""The safety supervisor: an explicit state machine between the controller and the chassis.

States (docs/CONTROL_LAW.md section 12):

``STARTING``  links open, waiting for the version handshake, a ready estimate and an enabled chassis;
``TRACKING``  the controller's command is sent;
``DEGRADED``  still tracking, at reduced speed: telemetry late (> ``telemetry_degraded_after``) or GNSS
              stale while dead reckoning is allowed;
``STOPPING``  ramping (v, w) to zero along the current arc: end of trajectory, operator stop,
              telemetry silent (> ``telemetry_stop_after``), estimate too uncertain or not ready;
``STOPPED``   at rest after a normal stop (terminal for the session);
``FAULT``     zero command at once; reached after a stop caused by a fault, a non-finite controller
              output, a chassis fault/e-stop, or a start-up timeout. Leaving it needs an explicit operator
              action (:meth:`Supervisor.resume`), never a timer.

Pure: every decision is a function of the inputs passed to :meth:`Supervisor.step`; no clock is read.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import Literal

from protocols.configfile import positive, spec


class State(enum.Enum):
    STARTING = "starting"
    TRACKING = "tracking"
    DEGRADED = "degraded"
    STOPPING = "stopping"
    STOPPED = "stopped"
    FAULT = "fault"


class CommandMode(enum.Enum):
    """What the tick does with the controller's output in a state."""

    HOLD = "hold"  # chassis not yet tracking: send zero (keeps the watchdog fed once enabled)
    TRACK = "track"  # send the controller's command (scaled in DEGRADED)
    RAMP = "ramp"  # ramp to zero along the current arc, within the acceleration limits
    ZERO = "zero"  # send zero at once


@dataclass(frozen=True)
class SupervisorConfig:
    """The ``[supervisor]`` table."""

    telemetry_degraded_after: float = positive("s", 0.1, "chassis telemetry older than this: degraded")
    telemetry_stop_after: float = positive("s", 0.5, "chassis telemetry older than this: stop (fault)")
    max_sigma_xy: float = positive("m", 0.5, "position std above this: stop (fault)")
    max_sigma_theta: float = positive("rad", 0.2, "heading std above this: stop (fault)")
    uncertainty_grace: float = spec(
        0.15,
        unit="s",
        check=lambda x: 0 <= x < 5,
        rule="in [0, 5)",
        doc="the std must stay above its limit this long before the stop (one stalled tick is not a fault)",
    )
    on_gnss_loss: Literal["dead_reckon", "stop"] = spec(
        "dead_reckon", doc="GNSS stale: continue degraded on dead reckoning, or stop"
    )
    version_timeout: float = positive("s", 3.0, "wait this long for the chassis Version message at start")
    start_timeout: float = positive("s", 15.0, "handshake + ready estimate + enable must happen within this")
    degraded_speed_scale: float = spec(
        0.5, check=lambda x: 0 < x <= 1, rule="in (0, 1]", doc="command scale while degraded"
    )
    stopped_speed: float = positive("m/s", 0.005, "|v| and |w| below this count as at rest")
    max_round_trip: float = positive(
        "s", 0.25, "command round trip (median over controller.delay.window) above this: degraded"
    )

    def __post_init__(self) -> None:
        from protocols.configfile import ConfigError

        if self.telemetry_stop_after <= self.telemetry_degraded_after:
            raise ConfigError(
                "supervisor.telemetry_stop_after: must be greater than telemetry_degraded_after"
            )


_MODES = {
    State.STARTING: CommandMode.HOLD,
    State.TRACKING: CommandMode.TRACK,
    State.DEGRADED: CommandMode.TRACK,
    State.STOPPING: CommandMode.RAMP,
    State.STOPPED: CommandMode.ZERO,
    State.FAULT: CommandMode.ZERO,
}


# The members as module names for the comparisons of every tick: on Python 3.11 each ``State.X`` is
# a lookup through the enum's metaclass (~0.25 us, a dozen of them per tick).
_STARTING, _TRACKING, _DEGRADED = State.STARTING, State.TRACKING, State.DEGRADED
_STOPPING, _STOPPED, _FAULT = State.STOPPING, State.STOPPED, State.FAULT


@dataclass(slots=True)  # not frozen: a frozen __init__ costs ~8x in the tick
class SupervisorInputs:
    """Everything one supervisor decision depends on."""

    t: float  # [s] session time of this tick
    handshake_ok: bool  # version exchanged and fingerprint matched
    chassis_enabled: bool  # chassis Status reports ENABLED
    chassis_fault: str  # "" or a description of a chassis fault/e-stop
    telemetry_age: float  # [s] since the last valid chassis telemetry (inf: never)
    estimate_ready: bool
    sigma_xy: float  # [m]
    sigma_theta: float  # [rad]
    gnss_stale: bool
    command_finite: bool  # the controller's (v, w) were finite
    trajectory_done: bool
    stop_requested: bool  # Ctrl-C, SIGTERM, operator
    last_speed: float  # [m/s or rad/s] max(|v|, |w|) of the last command sent
    chassis_note: str = ""  # a latched chassis condition that is no fault but may explain one (AUTH)
    round_trip: float = math.nan  # [s] measured command round trip (median; nan: not measured yet)


@dataclass(frozen=True, slots=True)
class Transition:
    t: float
    previous: State
    state: State
    reason: str


class Supervisor:
    """The state machine. ``step`` returns the command mode for this tick; transitions are kept in
    ``transitions`` (and returned by ``step`` when one happens) for the session log."""

    def __init__(self, config: SupervisorConfig, t_start: float = 0.0) -> None:
        self.config = config
        self.state = _STARTING
        self.reason = "starting"
        self._t_start = t_start
        self._stop_is_fault = False
        self._uncertain_since: float | None = None
        self.transitions: list[Transition] = []

    def _go(self, t: float, state: State, reason: str) -> Transition:
        tr = Transition(t, self.state, state, reason)
        self.transitions.append(tr)
        self.state, self.reason = state, reason
        return tr

    @property
    def finished(self) -> bool:
        """True in a terminal state (the session ends unless the operator resumes a FAULT)."""
        return self.state in (_STOPPED, _FAULT)

    def resume(self, t: float) -> Transition | None:
        """The explicit operator action that leaves FAULT (back to STARTING: re-handshake, re-enable)."""
        if self.state is not _FAULT:
            return None
        self._t_start = t
        self._stop_is_fault = False
        return self._go(t, _STARTING, "operator resumed after fault")

    def mode(self) -> CommandMode:
        return _MODES[self.state]

    @property
    def speed_scale(self) -> float:
        return self.config.degraded_speed_scale if self.state is _DEGRADED else 1.0

    def _fault_reason(self, i: SupervisorInputs) -> str:
        """A reason to stop for a fault now, or ''. Order: most severe first."""
        c = self.config
        if i.chassis_fault:
            return f"chassis fault: {i.chassis_fault}"
        if i.telemetry_age > c.telemetry_stop_after:
            return f"chassis telemetry silent for more than {c.telemetry_stop_after:g} s"
        if not i.estimate_ready:
            return "pose estimate not ready"
        uncertain = ""
        if not (i.sigma_xy <= c.max_sigma_xy):
            uncertain = f"position uncertainty {i.sigma_xy:.3f} m above {c.max_sigma_xy:g} m"
        elif not (i.sigma_theta <= c.max_sigma_theta):
            uncertain = f"heading uncertainty {i.sigma_theta:.3f} rad above {c.max_sigma_theta:g} rad"
        if not uncertain:
            self._uncertain_since = None
        else:
            if self._uncertain_since is None:
                self._uncertain_since = i.t
            if i.t - self._uncertain_since >= c.uncertainty_grace - 1e-9:
                return f"{uncertain} for {i.t - self._uncertain_since:.2f} s"
        if i.gnss_stale and c.on_gnss_loss == "stop":
            return "GNSS stale and supervisor.on_gnss_loss = 'stop'"
        return ""

    def step(self, i: SupervisorInputs) -> tuple[CommandMode, Transition | None]:
        """Decide this tick's command mode from the inputs; at most one transition per tick."""
        c = self.config
        tr: Transition | None = None
        s = self.state
        if s is _STARTING:
            if i.stop_requested:
                tr = self._go(i.t, _STOPPED, "operator stop before tracking")
            elif i.chassis_fault:
                tr = self._go(i.t, _FAULT, f"chassis fault: {i.chassis_fault}")
            elif (
                i.handshake_ok
                and i.chassis_enabled
                and i.estimate_ready
                and i.telemetry_age <= c.telemetry_degraded_after
            ):
                tr = self._go(i.t, _TRACKING, "handshake done, estimate ready, chassis enabled")
            elif i.t - self._t_start > c.start_timeout:
                missing = [
                    name
                    for name, ok in (
                        ("version handshake", i.handshake_ok),
                        ("chassis enabled", i.chassis_enabled),
                        ("ready estimate", i.estimate_ready),
                        ("telemetry", i.telemetry_age <= c.telemetry_degraded_after),
                    )
                    if not ok
                ]
                note = f"; {i.chassis_note}" if i.chassis_note else ""
                tr = self._go(
                    i.t,
                    _FAULT,
                    f"start timed out after {c.start_timeout:g} s waiting for {', '.join(missing)}{note}",
                )
        elif s in (_TRACKING, _DEGRADED):
            fault = self._fault_reason(i)
            if not i.command_finite:
                tr = self._go(i.t, _FAULT, "non-finite controller output")
            elif i.chassis_fault:
                tr = self._go(i.t, _FAULT, fault)
            elif fault:
                self._stop_is_fault = True
                tr = self._go(i.t, _STOPPING, fault)
            elif i.stop_requested:
                tr = self._go(i.t, _STOPPING, "operator stop")
            elif i.trajectory_done:
                tr = self._go(i.t, _STOPPING, "end of trajectory")
            else:
                late = i.telemetry_age > c.telemetry_degraded_after
                slow = i.round_trip > c.max_round_trip  # nan (not measured) compares False
                want = _DEGRADED if (late or slow or i.gnss_stale) else _TRACKING
                if want is not s:
                    if want is not _DEGRADED:
                        why = "sensors fresh again"
                    elif late:
                        why = "chassis telemetry late"
                    elif slow:
                        why = (
                            f"command round trip {i.round_trip * 1e3:.0f} ms above "
                            f"{c.max_round_trip * 1e3:.0f} ms"
                        )
                    else:
                        why = "GNSS stale: dead reckoning"
                    tr = self._go(i.t, want, why)
        elif s is _STOPPING:
            if not i.command_finite:
                tr = self._go(i.t, _FAULT, "non-finite controller output")
            elif i.chassis_fault and not self._stop_is_fault:
                self._stop_is_fault = True
                tr = self._go(i.t, _FAULT, f"chassis fault: {i.chassis_fault}")
            elif i.last_speed <= c.stopped_speed:
                end = _FAULT if self._stop_is_fault else _STOPPED
                tr = self._go(i.t, end, f"at rest after: {self.reason}")
        return self.mode(), tr


def finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)

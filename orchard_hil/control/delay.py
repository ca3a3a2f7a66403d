"""Input-delay and actuator-lag compensation: pure math, no clock, no I/O (docs/CONTROL_LAW.md section 18).

A command the host sends at t acts on the chassis only after the loop's dead time D: the command's
way out, the chassis' own processing, and the age of the telemetry the estimate was built from.
Seen from the estimate, the chassis is the plant of Eq. (D1): the body rates follow the command
sent D earlier through the first-order lag of its wheel loops (time constant tau).

Two parts compensate it, as the input-delay compensation of the MPC lateral controllers of
autonomous-driving stacks does:

- :class:`CommandBuffer` keeps the commands sent but not yet acting (sent in [t - D, t)), and
  :func:`predict` carries the estimated pose forward over D with them through the lag, Eq. (D2-D5).
  The controller is then given the predicted pose and the reference at t + D (Eq. D6).
- :func:`lag_lead` is the inner-loop account of the lag (Eq. D7-D11): the yaw-rate command leads
  the law's desired rate so that the lagging actual rate follows the desired one.

:class:`DelayConfig` is the ``[controller.delay]`` table. With ``mode = "off"`` (the default) none
of this runs and the loop is the paper's law as before, bit for bit.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Literal

from orchard_hil.control.angles import wrap
from protocols.configfile import closed_interval, non_negative, positive, spec

DelayMode = Literal["off", "fixed", "measured"]


@dataclass(frozen=True)
class DelayConfig:
    """``[controller.delay]``: input-delay compensation and the actuator lag term."""

    mode: DelayMode = spec(
        "off",
        doc="off: the law as written; fixed: predict over `seconds`; measured: predict over the "
        "measured command round trip (median over `window`), `seconds` until the first is measured",
    )
    seconds: float = non_negative(
        "s",
        0.1,
        "dead time predicted over in mode fixed (command out + telemetry back); measured: the start value",
    )
    actuator_time_constant: float = non_negative(
        "s",
        0.0,
        "first-order lag of the chassis' wheel loops, for the prediction and the yaw-rate lead (0: none)",
    )
    window: int = spec(
        20,
        unit="samples",
        check=lambda n: 1 <= n <= 10000,
        rule="in [1, 10000]",
        doc="round-trip samples the median and p95 are taken over (one per Status whose echo advanced)",
    )
    prediction_step: float = positive("s", 0.005, "longest integration step of the prediction")
    telemetry_share: float = closed_interval(
        0.0,
        1.0,
        "-",
        0.5,
        "share of the dead time that is the chassis telemetry's way back: GNSS data is applied that "
        "much after it arrives, on the telemetry's time base (0: as it arrives)",
    )
    response_window: float = positive(
        "s", 20.0, "the actuator response is fitted over the last this much of the session (summary, replay)"
    )

    @property
    def active(self) -> bool:
        return self.mode != "off"


@dataclass(slots=True)  # not frozen: a frozen __init__ costs ~5x in the tick
class SentCommand:
    """A drive command as sent: session time t [s], v [m/s], w [rad/s]."""

    t: float
    v: float
    w: float


@dataclass(slots=True)  # not frozen: a frozen __init__ costs ~5x in the tick
class Prediction:
    """The pose [m, m, rad] and the actual body rates v [m/s], w [rad/s] at the end of a prediction."""

    x: float
    y: float
    theta: float
    v: float
    w: float


class CommandBuffer:
    """The commands sent in the last ``keep`` seconds, oldest first, and the one acting before them.

    :func:`predict` needs every command sent in [t - D, t) and the last one sent at or before t - D
    (the one acting at t): :meth:`prune` keeps exactly those for any D <= ``keep``.
    """

    def __init__(self, keep: float) -> None:
        if not keep >= 0:
            raise ValueError(f"keep must be >= 0, got {keep}")
        self.keep = keep  # [s]
        self._commands: deque[SentCommand] = deque()

    def __len__(self) -> int:
        return len(self._commands)

    @property
    def commands(self) -> Sequence[SentCommand]:
        return tuple(self._commands)

    def push(self, t: float, v: float, w: float) -> None:
        """The command (v [m/s], w [rad/s]) sent at ``t`` [s]; times must not decrease."""
        if self._commands and t < self._commands[-1].t:
            raise ValueError(f"command times must not decrease: {t} after {self._commands[-1].t}")
        self._commands.append(SentCommand(t, v, w))
        self.prune(t)

    def prune(self, t: float) -> None:
        """Forget commands no prediction at ``t`` [s] over at most ``keep`` can need."""
        c = self._commands
        while len(c) >= 2 and c[1].t <= t - self.keep:
            c.popleft()

    def clear(self) -> None:
        self._commands.clear()


def _relax(rate: float, target: float, h: float, time_constant: float) -> tuple[float, float]:
    """Eq. (D3) over one step of ``h`` [s]: (rate at the end, mean rate over the step)."""
    if time_constant <= 0.0:
        return target, target
    decay = -math.expm1(-h / time_constant)  # 1 - exp(-h / tau)
    gap = rate - target
    return target + gap * (1.0 - decay), target + gap * time_constant * decay / h


def _arc(x: float, y: float, theta: float, v: float, w: float, h: float) -> tuple[float, float, float]:
    """Eq. (6) over ``h`` [s] at constant (v, w): the chord v h sinc(w h / 2) at the mid-step heading."""
    half = 0.5 * w * h
    sinc = 1.0 - half * half / 6.0 if abs(half) < 1e-4 else math.sin(half) / half
    chord = v * h * sinc
    mid = theta + half
    return x + chord * math.cos(mid), y + chord * math.sin(mid), theta + 2.0 * half


def predict(
    x: float,
    y: float,
    theta: float,
    v: float,
    w: float,
    commands: Iterable[SentCommand],
    t: float,
    delay: float,
    time_constant: float = 0.0,
    max_step: float = 0.005,
) -> Prediction:
    """The pose and actual rates at ``t + delay`` [s], from the estimate at ``t`` (Eq. D2-D5).

    ``(x, y, theta)`` [m, m, rad] and the actual rates ``(v, w)`` [m/s, rad/s] are the estimate at
    ``t``. ``commands`` (oldest first) are the commands sent, each acting ``delay`` [s] after it was
    sent until the next one acts (Eq. D1): over [t, t + delay] that is the last one sent at or
    before t - delay, then those sent in (t - delay, t). Without any sent that early the estimated
    rates are held until the first one acts. The rates follow the acting command through the
    first-order lag ``time_constant`` [s] (0: at once), Eq. (D3); the pose follows Eq. (6) in steps
    of at most ``max_step`` [s] at the step's mean rates (Eq. D4), so the heading is exact.
    ``delay <= 0`` returns the estimate unchanged.
    """
    if not delay > 0.0:
        return Prediction(x, y, theta, v, w)
    if not max_step > 0.0:
        raise ValueError(f"max_step must be > 0, got {max_step}")
    start = t - delay
    acting: SentCommand | None = None
    later: list[SentCommand] = []
    for c in commands:
        if c.t <= start:
            acting = c
        elif c.t < t:
            later.append(c)
        else:
            break
    target_v, target_w = (acting.v, acting.w) if acting is not None else (v, w)
    a = t
    bounds = [c.t + delay for c in later] + [t + delay]
    targets = [(c.v, c.w) for c in later]
    for i, b in enumerate(bounds):
        span = b - a
        if span > 0.0:
            n = max(1, math.ceil(span / max_step - 1e-9))
            h = span / n
            for _ in range(n):
                v_end, v_mean = _relax(v, target_v, h, time_constant)
                w_end, w_mean = _relax(w, target_w, h, time_constant)
                x, y, theta = _arc(x, y, theta, v_mean, w_mean, h)
                v, w = v_end, w_end
            a = b
        if i < len(targets):
            target_v, target_w = targets[i]
    return Prediction(x, y, wrap(theta), v, w)


def lag_lead(desired: float, previous: float | None, dt: float, time_constant: float) -> float:
    """The command whose lagged response follows ``desired`` (Eq. D11).

    ``desired`` is the law's rate now, ``previous`` its value one step of ``dt`` [s] earlier (None:
    the first step, no lead). The change of the desired rate over the last step is extrapolated
    one step ahead and divided by the fraction 1 - exp(-dt / tau) of a change the lag passes in a
    step held at the command (the zero-order-hold form of Eq. D10): a ramp is followed without
    the standing error tau * slope of the plain law. ``time_constant <= 0`` returns ``desired``.
    """
    if time_constant <= 0.0 or previous is None or not dt > 0.0:
        return desired
    return desired + (desired - previous) / -math.expm1(-dt / time_constant)

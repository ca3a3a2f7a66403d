"""The command round trip and the actuator response, measured from what the chassis sends back.

Pure: numbers in, numbers out; the tick feeds it the times it sent its commands and the Status
messages it received, so a re-run measures the same round trips bit for bit.

Round trip (docs/CONTROL_LAW.md section 18, Eq. D12-D14). Each drive command carries a 4-bit rolling
counter (the k-th command sent on a link has counter k mod 16) and the chassis echoes the counter of
the last command it applied in every Status (``last_command_counter``). :class:`RoundTripMeter` knows
when each command was sent; the echo names one of them only up to a multiple of 16. The first echo
of an enabled chassis is anchored at enable (Eq. D12: from the command sent with the first ENABLE
on, the newest candidate whose round trip is longer than a not-enabled Status that arrived after the
ENABLE shows it must be). When the host sent more than one ENABLE before the chassis reported
ENABLED (a lost ENABLE, or a round trip longer than the retry period), the echo cannot tell which one
the chassis took: the first echoes wait for a lap-free prior, the round trip of one timed Version
request, and the anchor is the candidate nearest it (Eq. D12a; :meth:`RoundTripMeter.prior`). Each
later one is the candidate that keeps the round trip nearest its
median (Eq. D13: the echo only moves forward, the round trip changes slowly, and a chassis that
stalled may apply 16 or more commands at once). Each Status whose echo moved gives one sample
(Eq. D14): the echoed command had been applied when the Status left and the next one had not, so
both ways of the link and the chassis' processing lie between the Status' arrival minus the next
command's send time and its arrival minus the echoed command's send time. A chassis of protocol 1.2
also says how long before the Status left it had taken the echoed command in (``command_age``,
SPEC.md 8.4), and the sample is the arrival minus the send time minus that age (Eq. D19), kept only
while it lies in the bracket within the age's rounding (else counted in ``rejected`` and dropped);
without an age (a 1.1 chassis) the sample is the middle of the bracket (one command period wide:
where in it the Status left is what the echo cannot tell).

Actuator response (Eq. D15, D16): :func:`fit_actuator_response` fits a dead time and a first-order
time constant to the wheel speeds the chassis measured against those the host commanded.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

COUNTER_MODULO = 16  # the E2E rolling counter of SPEC.md 2.2: 4 bits
AGE_RESOLUTION = 0.001  # [s] Status.command_age's unit (SPEC.md 8.4): rounded, so +-half of it
PERIOD_SPAN = 8 * COUNTER_MODULO  # send times the command period is the mean spacing of


def age_sample(t: float, t_sent: float, age: float) -> float:
    """Eq. (D19): the round trip [s] of a Status arriving at ``t`` [s] that echoes the command sent at
    ``t_sent`` [s], taken in ``age`` [s] before the Status left the chassis."""
    return t - t_sent - age


def age_in_bracket(
    age: float, spacing: float, period: float, tolerance: float = 0.5 * AGE_RESOLUTION
) -> bool:
    """Eq. (D19)'s check against the echo's bracket (docs/CONTROL_LAW.md 18.4): an age [s] the echo
    allows, the next command having been sent ``spacing`` [s] after the echoed one (inf: not yet).
    Never negative beyond the age's rounding ``tolerance`` [s]; at most the spacing plus one command
    ``period`` [s] (the next command's way out may be that much longer) plus the rounding."""
    return -tolerance <= age < spacing + period + tolerance


def percentile(sorted_values: Sequence[float], q: float) -> float:
    """The ``q`` [%] percentile of ascending ``sorted_values``, interpolated linearly between ranks
    (numpy's default); nan for no values."""
    n = len(sorted_values)
    if n == 0:
        return math.nan
    pos = (n - 1) * q / 100.0
    lo = math.floor(pos)
    hi = min(lo + 1, n - 1)
    frac = pos - lo
    return sorted_values[lo] + (sorted_values[hi] - sorted_values[lo]) * frac


@dataclass(frozen=True, slots=True)
class RoundTripSample:
    """One measured round trip: the Status arrival ``t`` [s], the echoed command's index (commands
    sent so far, from 0), its send time [s], and the round trip ``seconds`` [s]: with the chassis'
    ``age`` [s] of the command, ``t - t_sent - age`` (Eq. D19); without one (None) the middle of the
    bracket the echo gives, (``lower``, ``upper``] [s] (Eq. D14): the echoed command was applied
    when the Status left, the next one was not."""

    t: float
    index: int
    t_sent: float
    seconds: float
    lower: float
    upper: float
    age: float | None = None


@dataclass(frozen=True, slots=True)
class RoundTripStats:
    """Median and p95 [s] over the window (nan before the first sample), samples in the window and
    in all, echoes that could not be matched to a sent command, samples dropped because the age put
    them outside the bracket (Eq. D19), and samples from the echo alone (no age: Eq. D14)."""

    median: float
    p95: float
    window: int
    samples: int
    unmatched: int
    rejected: int = 0
    echo_only: int = 0


class RoundTripMeter:
    """The command round trip from the chassis' counter echo (module docstring, Eq. D12-D14).

    Call :meth:`sent` once for every drive command in the order they are sent (``enable=True`` when
    an ENABLE went out just before it), and :meth:`status` for every Status received, in arrival
    order. ``window`` samples make the median and p95; ``history`` send times are kept (4096: the
    echoes that waited for the prior of Eq. (D12a), up to ~2 s, still find their commands at 1 kHz).
    ``age_tolerance`` [s]: how far outside the bracket an age-based sample may lie (Eq. D19).
    """

    def __init__(
        self,
        window: int = 20,
        history: int = 256 * COUNTER_MODULO,
        age_tolerance: float = 0.5 * AGE_RESOLUTION,
    ) -> None:
        if window < 1:
            raise ValueError(f"window must be >= 1, got {window}")
        if history < COUNTER_MODULO:
            raise ValueError(f"history must be >= {COUNTER_MODULO}, got {history}")
        self._window: deque[float] = deque(maxlen=window)
        self._stats: RoundTripStats | None = None  # cache of stats(), dropped with each change
        self._sent: deque[float] = deque(maxlen=history)  # send times of the newest commands
        self._next = 0  # index of the next command to be sent
        self._floor: int | None = None  # index of the command sent with the first ENABLE
        self._t_enable = 0.0  # [s] its send time
        self._lower = 0.0  # [s] the round trip is longer than this (Eq. D12, the bracket)
        self._enables = 0  # ENABLEs sent since the floor's: more than one and (D12) is ambiguous
        self._prior: float | None = None  # [s] the lap-free prior of Eq. (D12a), once given
        self._without_prior = False  # no prior came: the ambiguous anchor falls back to (D12)
        self._deferred: list[tuple[float, int, float | None]] = []  # enabled Status awaiting the prior
        self._echo: int | None = None  # index of the last echoed command, once anchored
        self._enabled = False  # the last Status said ENABLED
        self.samples = 0
        self.unmatched = 0
        self.rejected = 0  # age-based samples outside the bracket (Eq. D19): dropped
        self.echo_only = 0  # samples without an age (Eq. D14)
        self.age_tolerance = age_tolerance
        self.last: RoundTripSample | None = None
        self.last_rejected: RoundTripSample | None = None  # the newest dropped one, for the log

    @property
    def next_counter(self) -> int:
        """The rolling counter the next drive command goes out with."""
        return self._next % COUNTER_MODULO

    def sent(self, t: float, enable: bool = False) -> int:
        """A drive command went out at ``t`` [s] (after an ENABLE if ``enable``); returns its counter."""
        index = self._next
        self._sent.append(t)
        self._next += 1
        if enable and self._floor is None:
            self._floor, self._t_enable, self._lower = index, t, 0.0
            self._enables, self._prior, self._without_prior = 1, None, False
            self._deferred.clear()
        elif enable and self._echo is None:
            self._enables += 1  # a retry before any echo was anchored: which ENABLE was taken?
        return index % COUNTER_MODULO

    @property
    def awaiting_prior(self) -> bool:
        """Whether enabled Status messages wait for a lap-free prior (Eq. D12a): more than one ENABLE
        went out before the chassis reported ENABLED, and neither :meth:`prior` nor
        :meth:`without_prior` has been called since."""
        return bool(self._deferred)

    def prior(self, seconds: float) -> list[RoundTripSample]:
        """Eq. (D12a): ``seconds`` [s], a round trip measured on the link by other means (the host
        times one Version request), anchors the echoes that waited for it: the candidate from the
        first ENABLE's command on whose round trip is nearest it. Returns the samples the waiting
        Status messages give, in their order (as :meth:`status` would have)."""
        self._prior = seconds
        return self._replay_deferred()

    def without_prior(self) -> list[RoundTripSample]:
        """No prior can be had (the Version request went unanswered): the waiting echoes are anchored
        by Eq. (D12) from the first ENABLE, as if it had been taken. Returns their samples."""
        self._without_prior = True
        return self._replay_deferred()

    def _replay_deferred(self) -> list[RoundTripSample]:
        waiting, self._deferred = self._deferred, []
        samples = []
        for t, counter, age in waiting:
            sample = self.status(t, True, counter, age)
            if sample is not None:
                samples.append(sample)
        return samples

    def _candidates(self, counter: int, first: int, t: float) -> list[tuple[int, float]]:
        """(index, send time) of every kept command from ``first`` on with this counter, sent by ``t``."""
        oldest = self._next - len(self._sent)
        n = max(first, oldest)
        n += (counter - n) % COUNTER_MODULO
        out = []
        while n < self._next:
            t_sent = self._sent[n - oldest]
            if t_sent > t:
                break
            out.append((n, t_sent))
            n += COUNTER_MODULO
        return out

    def _period(self) -> float:
        """The command period [s]: the mean spacing of the newest :data:`PERIOD_SPAN` send times (0
        before two). Not over the whole history: that is long so that echoes waiting for the prior
        of Eq. (D12a) still find their commands, while the period is the loop's of the last second
        or so, as it was when the history was that long."""
        sent = self._sent
        n = min(len(sent), PERIOD_SPAN)
        return (sent[-1] - sent[-n]) / (n - 1) if n >= 2 else 0.0

    def _nearest(
        self, found: list[tuple[int, float]], t: float, median: float, held: float
    ) -> list[tuple[int, float]]:
        """The candidate whose round trip is nearest the median (all of them before a median exists);
        ``held`` [s] is what a sample takes off ``t - t_sent``: the age, or half a period (Eq. D14)."""
        if not found or not math.isfinite(median):
            return found
        return [min(found, key=lambda c: abs(t - c[1] - held - median))]

    def status(
        self, t: float, enabled: bool, counter: int, age: float | None = None
    ) -> RoundTripSample | None:
        """A Status arrived at ``t`` [s] echoing ``counter``; ``enabled``: it reports ENABLED; ``age``
        [s]: its ``command_age`` when the chassis knows it (None: a 1.1 chassis, or not known).

        Returns the new sample when the echo moved to a command not echoed before (and, with an
        age, the sample lies in its bracket), else None.
        """
        counter %= COUNTER_MODULO
        if not enabled:
            if self._enabled:  # the enabled period ended: the next ENABLE anchors again
                self._floor = None
                self._deferred.clear()
            elif self._floor is not None:  # sent before the chassis had the ENABLE: Eq. (D12)
                self._lower = max(self._lower, t - self._t_enable)
            self._echo = None
            self._enabled = False
            return None
        self._enabled = True
        median = self.stats().median
        # what a sample takes off t - t_sent: the age (Eq. D19), or half a period (Eq. D14)
        held = age if age is not None else 0.5 * self._period()
        if self._echo is not None:
            # Eq. (D13): the smallest step forward (the last echo itself: no newer command applied,
            # no sample) while its round trip is within -4 and +12 command periods of the median;
            # else (a chassis that stalled applied 16 or more at once; a long host stall stamped
            # this Status late; the last echo was taken a lap too far) the candidate nearest the
            # median, from one lap before the last echo on, so a lap error is not carried on
            found = self._candidates(counter, self._echo, t)[:1]
            if math.isfinite(median):
                h = self._period()
                rt = t - found[0][1] - held if found else math.nan  # Eq. (D19) or (D14)
                if not median - 4.0 * h <= rt <= median + 12.0 * h:
                    back = self._candidates(counter, self._echo - COUNTER_MODULO + 1, t)
                    found = self._nearest(back, t, median, held)
            if found and found[0][0] == self._echo:
                return None
        elif self._floor is not None:
            if self._enables > 1 and self._prior is None and not self._without_prior:
                # Eq. (D12a): which ENABLE the chassis took, the echo cannot tell: wait for the prior
                self._deferred.append((t, counter, age))
                return None
            found = self._candidates(counter, self._floor, t)
            if self._enables > 1 and self._prior is not None:
                # Eq. (D12a): the candidate whose round trip is nearest the prior
                found = self._nearest(found, t, self._prior, held)
            else:
                # Eq. (D12): from the ENABLE's command on, the newest longer than the bracket's bound
                # (which a late-stamped Status may have raised too far: then the longest, the one
                # nearest the bound)
                longer = [c for c in found if t - c[1] > self._lower]
                found = longer[-1:] if longer else found[:1]
        else:
            # no anchor (a chassis enabled before the host started, or after an unmatched echo)
            found = self._candidates(counter, 0, t)
            found = self._nearest(found, t, median, held)[-1:]  # without a median: the newest
        if not found:
            # no command sent with that counter: a stale echo, or more lost than the unwrapping spans
            self.unmatched += 1
            self._stats = None
            self._echo = None
            self._floor = None
            return None
        index, t_sent = found[0]
        self._echo = index
        # Eq. (D14): applied when the Status left, so the round trip is at most t - t_sent; the next
        # command was not, so it is more than t - its send time (one command period after this one
        # while it was not sent by t)
        upper = t - t_sent
        oldest = self._next - len(self._sent)
        t_next = self._sent[index + 1 - oldest] if index + 1 < self._next else math.inf
        lower = t - t_next if t_next <= t else max(upper - self._period(), 0.0)
        if age is None:
            self.echo_only += 1
            sample = RoundTripSample(t, index, t_sent, 0.5 * (lower + upper), lower, upper)
        else:
            # Eq. (D19), checked against the bracket of Eq. (D14): above it within the age's
            # rounding (an age is never negative), below it within the rounding plus one command
            # period (the next command may reach the chassis up to a period later than its send
            # spacing says: the way out jitters, and a sample must not be dropped for its
            # successor's delay). Outside, the age and the host's send times disagree (an age stamped
            # at another moment, in other units or of another command): dropped and counted, the
            # unwrapping kept. (A lap error moves the sample and the bracket alike: that is Eq.
            # (D13)'s to catch, not this check's.)
            sample = RoundTripSample(t, index, t_sent, age_sample(t, t_sent, age), lower, upper, age)
            if not age_in_bracket(age, upper - lower, self._period(), self.age_tolerance):
                self.rejected += 1
                self.last_rejected = sample
                self._stats = None
                return None
        self._window.append(sample.seconds)
        self._stats = None
        self.samples += 1
        self.last = sample
        return sample

    def stats(self) -> RoundTripStats:
        if self._stats is None:
            values = sorted(self._window)
            self._stats = RoundTripStats(
                median=percentile(values, 50.0),
                p95=percentile(values, 95.0),
                window=len(values),
                samples=self.samples,
                unmatched=self.unmatched,
                rejected=self.rejected,
                echo_only=self.echo_only,
            )
        return self._stats


# -- the actuator response -----------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class ActuatorResponse:
    """A first-order-plus-dead-time fit of measured against commanded wheel speeds (Eq. D15, D16).

    ``dead_time`` [s]: from sending a command to its first effect in the telemetry as received (both
    ways of the link included); ``time_constant`` [s]: the lag of the wheel loops; ``rms`` [m/s]:
    the residual of the fit; ``explained``: 1 - (residual / variance of the measured speeds);
    ``samples``: wheel-speed samples used.
    """

    dead_time: float
    time_constant: float
    rms: float
    explained: float
    samples: int


def wheel_commands(v: np.ndarray, w: np.ndarray, track_width: float) -> tuple[np.ndarray, np.ndarray]:
    """Eq. (1) inverted: the commanded (left, right) wheel speeds [m/s] of body commands (v, w)."""
    half = 0.5 * track_width * np.asarray(w, dtype=np.float64)
    v = np.asarray(v, dtype=np.float64)
    return v - half, v + half


def _output_error(
    t_command: np.ndarray,
    u_all: np.ndarray,
    t_m: np.ndarray,
    y: np.ndarray,
    dead: np.ndarray,
    taus: np.ndarray,
) -> np.ndarray:
    """The sum of squared output errors (D, T) of Eq. (D16) for every dead time and time constant."""
    dt = np.diff(t_m)  # (m-1,)
    decay = np.exp(-dt[:, None] / taus[None, :])  # (m-1, T): what is left of a gap after each interval
    # the command acting over each measurement interval (held: the last one sent by its middle - d)
    mid = t_m[:-1] + 0.5 * dt
    idx = np.searchsorted(t_command, mid[None, :] - dead[:, None], side="right") - 1  # (D, m-1)
    u = u_all[np.clip(idx, 0, None)]  # (D, m-1, k)
    state = np.broadcast_to(y[0], (len(dead), len(taus), y.shape[1])).copy()  # (D, T, k)
    sse = np.zeros((len(dead), len(taus)))
    for i in range(len(dt)):
        ui = u[:, i][:, None, :]  # (D, 1, k)
        state = ui + (state - ui) * decay[i][None, :, None]
        sse += np.sum((state - y[i + 1][None, None, :]) ** 2, axis=2)
    return sse


def fit_actuator_response(
    t_command: np.ndarray,
    command: np.ndarray,
    t_measured: np.ndarray,
    measured: np.ndarray,
    *,
    max_dead_time: float = 0.4,
    max_time_constant: float = 0.4,
    resolution: float = 0.005,
) -> ActuatorResponse | None:
    """Fit y = lag(u(t - dead_time), time_constant) to wheel speeds by output error (Eq. D15, D16).

    ``t_command`` (n,) [s] send times and ``command`` (n, k) the commanded wheel speeds [m/s] (held
    until the next); ``t_measured`` (m,) [s] arrival times and ``measured`` (m, k) the measured ones.
    Dead times in [0, ``max_dead_time``] and time constants in (0, ``max_time_constant``] [s] are
    searched on a grid 4 x ``resolution`` apart, then at ``resolution`` about the best; each pair is
    simulated from the first measured speed on (the exact first-order step response over each
    measurement interval) and the least-squares pair is returned. None when there is too little
    (fewer than 50 samples) or no motion (measured speeds all within 1 mm/s).
    """
    t_command = np.asarray(t_command, dtype=np.float64)
    t_measured = np.asarray(t_measured, dtype=np.float64)
    if len(t_command) == 0 or len(t_measured) == 0:
        return None
    u_all = np.asarray(command, dtype=np.float64).reshape(len(t_command), -1)
    y = np.asarray(measured, dtype=np.float64).reshape(len(t_measured), -1)
    keep = t_measured >= t_command[0] + max_dead_time
    t_m, y = t_measured[keep], y[keep]
    if len(t_m) < 50 or float(np.ptp(y)) < 1e-3:
        return None
    coarse = 4.0 * resolution
    dead = np.arange(0.0, max_dead_time + 1e-9, coarse)
    taus = np.arange(coarse, max_time_constant + 1e-9, coarse)
    sse = _output_error(t_command, u_all, t_m, y, dead, taus)
    jd, jt = np.unravel_index(int(np.argmin(sse)), sse.shape)
    span = np.arange(-3, 4) * resolution
    dead = np.clip(dead[jd] + span, 0.0, max_dead_time)
    taus = np.clip(taus[jt] + span, resolution, max_time_constant)
    sse = _output_error(t_command, u_all, t_m, y, dead, taus)
    jd, jt = np.unravel_index(int(np.argmin(sse)), sse.shape)
    best = float(sse[jd, jt])
    var = float(np.sum((y - y.mean(axis=0)) ** 2))
    n = y.size
    return ActuatorResponse(
        dead_time=float(dead[jd]),
        time_constant=float(taus[jt]),
        rms=math.sqrt(best / n),
        explained=1.0 - best / var if var > 0 else math.nan,
        samples=int(n),
    )

"""The command round trip from the chassis' counter echo and the actuator response fit (Eq. D12-D16)."""

from __future__ import annotations

import heapq
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from orchard_hil.run.roundtrip import (
    AGE_RESOLUTION,
    RoundTripMeter,
    RoundTripSample,
    age_sample,
    fit_actuator_response,
    percentile,
    wheel_commands,
)
from protocols.codec import round_half_away


def echo_session(
    *,
    out: float,
    back: float,
    period: float = 0.01,
    status_period: float = 0.1,
    jitter: float = 0.0,
    enable_at: int | None = 30,
    disable: tuple[int, int] | None = None,
    n: int = 600,
    seed: int = 0,
    stalls: tuple[tuple[float, float], ...] = (),
    host_stalls: tuple[tuple[float, float], ...] = (),
    laps_off: list[float] | None = None,
    ages: bool = False,
    enable_retry: int | None = None,
    lost_enables: int = 0,
    lost_requests: int = 0,
    samples: list[tuple[float, int]] | None = None,
) -> tuple[RoundTripMeter, list[tuple[float, float, float]]]:
    """A chassis behind a link with ``out`` / ``back`` [s] one-way delays (plus up to ``jitter``).  The
    host sends one drive command per ``period`` (an ENABLE with command ``enable_at``; a DISABLE with
    the first of ``disable`` and an ENABLE again with the second); the chassis applies drive commands
    only while enabled and sends a Status every ``status_period`` echoing the counter of the last one it
    applied. With ``enable_retry`` the host sends the ENABLE again every that many commands until it
    receives an enabled Status (as ``[loop] enable_retry`` does); the first ``lost_enables`` ENABLE
    frames are lost on the way. While the meter waits for a prior (Eq. D12a) the host sends a Version
    request with its next command and gives the meter the request's round trip when the Version arrives,
    again after 0.5 s without one (the first ``lost_requests`` requests are lost; after three the meter
    goes on without a prior), as the Tick does. During each of ``stalls`` ((start, end) [s]) the chassis
    does nothing; at its end it takes every command that arrived meanwhile, then sends the Status
    messages that fell due (as the emulator catches up after its process stalled). Returns the meter
    and, for every Status whose echo named a command not echoed before, (arrival, arrival minus the
    echoed command's send time, the true round trip: that minus the wait from applying the command to
    sending the Status). With ``laps_off`` a sample that names a command a multiple of 16 off is
    appended there (its arrival) instead of failing. With ``ages`` each Status carries the chassis'
    command age as SPEC.md 8.4 has it (the wait, rounded to 1 ms) and the samples are Eq. (D19)'s,
    checked against the bracket within the rounding and the way out's ``jitter``. ``samples`` gets
    (arrival, echoed index) of every sample the meter gave.
    """
    rng = np.random.default_rng(seed)
    meter = RoundTripMeter(window=20, age_tolerance=0.5 * AGE_RESOLUTION + jitter + 1e-9)
    events: list[tuple[float, float, int, str, tuple]] = []  # (time, then, order, kind, payload)
    order = 0

    def push(t: float, kind: str, payload: tuple) -> None:
        nonlocal order
        then = t
        if kind in ("status", "version"):
            for a, b in host_stalls:
                if a <= t < b:  # the host's reader stamps what arrived meanwhile at the stall's end
                    t, then = b, t
        if kind in ("chassis", "emit", "answer"):
            # postponed to the stall's end: commands first, then the Status. Overlapping stalls are
            # one stall over their union: the chassis does nothing until the last of them ends
            stalled = [(a, b) for a, b in stalls if a <= t < b]
            while stalled:
                t, then = max(b for _, b in stalled), (then if kind == "chassis" else math.inf)
                stalled = [(a, b) for a, b in stalls if a <= t < b]
        heapq.heappush(events, (t, then, order, kind, payload))
        order += 1

    for k in range(n):
        push(k * period, "host", (k,))
    for j in range(1, int(n * period / status_period) + 1):
        push(j * status_period + 1e-4, "emit", ())
    enabled = enable_at is None
    echo, applied_at, echoed = 0, -1.0, set()
    truth: list[tuple[float, float, float]] = []
    sent_at: dict[int, float] = {}
    last_arrival = 0.0
    seen_enabled = False  # the host has received an enabled Status
    last_enable = -1  # the command the newest ENABLE went with
    enables_sent = requests_sent = requests_for_prior = 0
    request_at: float | None = None  # [s] the timed Version request out
    # per Status arrival (in arrival order: two may arrive at one instant): (echoed index, wait,
    # arrival minus when it left, truth entry or None)
    status_truth: dict[float, list[tuple[int, float, float, tuple[float, float, float] | None]]] = {}

    def check(got: RoundTripSample, t: float, age: float | None) -> None:
        index, wait, late, entry = status_truth[t].pop(0)
        if samples is not None:
            samples.append((t, got.index))
        if laps_off is not None and got.index != index:
            assert (got.index - index) % 16 == 0
            laps_off.append(late)  # how late the host's stall stamped it
            return
        assert entry is not None, f"sample from a stale echo at {t}"
        assert got.upper == pytest.approx(entry[1], abs=1e-12)
        assert got.index == index
        # Eq. (D14): the true round trip is in the bracket (the next command's way out may
        # have been up to the jitter shorter; after the last command there is no next), the
        # sample its middle
        assert got.lower - jitter - 1e-9 < entry[2] or index == n - 1
        assert entry[2] <= got.upper + 1e-9
        if got.age is None:
            assert got.seconds == pytest.approx(0.5 * (got.lower + got.upper), abs=1e-12)
        else:  # Eq. (D19): the true round trip within the age's rounding
            assert got.seconds == age_sample(t, sent_at[index], got.age)
            assert abs(got.seconds - entry[2]) <= 0.5 * AGE_RESOLUTION + 1e-9
        assert got.upper - got.lower <= period + 1e-9

    while events:
        t, then, _, kind, payload = heapq.heappop(events)
        if kind == "host":  # the host's tick: send (control first), feed the meter
            (k,) = payload
            action = None
            if (enable_at is not None and k == enable_at) or (
                enable_retry is not None
                and last_enable >= 0
                and not seen_enabled
                and k - last_enable >= enable_retry
            ):
                action = "enable"
            if disable is not None and k == disable[0]:
                action = "disable"
            if disable is not None and k == disable[1]:
                action = "enable"
                seen_enabled = False
            if action is None and meter.awaiting_prior and (request_at is None or t - request_at >= 0.5):
                if requests_for_prior >= 3:
                    request_at, requests_for_prior = None, 0
                    for got in meter.without_prior():
                        check(got, got.t, got.age)
                else:
                    action, request_at = "version", t
                    requests_for_prior += 1
            if action == "enable":
                last_enable = k
                enables_sent += 1
            sent_at[k] = t
            counter = meter.sent(t, enable=action == "enable")
            assert counter == k % 16
            d = out + rng.uniform(0, jitter)
            if action == "enable" and enables_sent <= lost_enables:
                action = None  # the ENABLE frame is lost; its command arrives
            if action == "version":
                requests_sent += 1
                if requests_sent <= lost_requests:
                    action = None
            push(t + d, "chassis", (k, action))
        elif kind == "chassis":  # arrives at the chassis, in order, control before its command
            k, action = payload
            if action == "enable":
                enabled = True
            elif action == "disable":
                enabled = False
            elif action == "version":
                push(t, "answer", ())
            if enabled:
                echo, applied_at = k, t
        elif kind in ("emit", "answer"):
            arrival = max(t + back + rng.uniform(0, jitter), last_arrival)  # in order on the wire
            last_arrival = arrival
            if kind == "emit":
                push(arrival, "status", (enabled, echo, t - applied_at))
            else:
                push(arrival, "version", ())
        elif kind == "version":
            if request_at is not None and t > request_at:
                prior, request_at, requests_for_prior = t - request_at, None, 0
                for got in meter.prior(prior):
                    check(got, got.t, got.age)
        elif kind == "status":
            is_enabled, index, wait = payload
            seen_enabled = seen_enabled or is_enabled
            age = (
                round_half_away(wait / AGE_RESOLUTION) * AGE_RESOLUTION if ages and applied_at >= 0 else None
            )
            fresh = is_enabled and index not in echoed and index in sent_at
            entry = None
            if fresh and applied_at >= 0:
                echoed.add(index)
                entry = (t, t - sent_at[index], t - sent_at[index] - wait)
                truth.append(entry)
            status_truth.setdefault(t, []).append((index, wait, t - then, entry))
            sample = meter.status(t, is_enabled, index % 16, age)
            if sample is not None:
                assert sample.age == age
                check(sample, t, age)
    return meter, truth


@settings(max_examples=40)
@given(st.floats(0.0, 0.25), st.floats(0.0, 0.25), st.floats(0.0, 0.004), st.integers(0, 10**6))
def test_every_round_trip_is_the_echoed_commands_even_beyond_16_periods(out, back, jitter, seed):
    """Up to 0.5 s (50 command periods, the counter wraps three times): anchored at ENABLE, the
    echo names the right command every time, and every fresh echo gives a sample."""
    meter, truth = echo_session(out=out, back=back, jitter=jitter, seed=seed)
    stats = meter.stats()
    assert stats.samples == len(truth) > 20
    assert stats.unmatched == 0
    # the bracket's middle: the raw figure less half the gap to the next command (0 when it is not sent yet)
    period = 0.01
    expected = np.array([raw - min(0.5 * period, 0.5 * raw) for _, raw, _ in truth[-20:]])
    assert all(truth[k + 1][0] - truth[k][0] > 0.05 for k in range(len(truth) - 1))  # one Status each
    assert stats.median == pytest.approx(float(np.median(expected)))
    assert stats.p95 == pytest.approx(float(np.percentile(expected, 95)))
    # both ways within half a command period: the chassis echoes the newest it applied, a wait in
    # [0, period) before its Status that the middle of the bracket takes for half a period
    assert abs(stats.median - (out + back)) <= 0.5 * period + jitter * 2 + 1e-4


@settings(max_examples=20)
@given(st.floats(0.0, 0.2), st.floats(0.0, 0.2), st.integers(0, 10**6))
def test_a_disable_and_enable_anchors_again(out, back, seed):
    meter, truth = echo_session(out=out, back=back, disable=(200, 300), seed=seed)
    assert meter.stats().samples == len(truth)
    assert meter.stats().unmatched == 0


@settings(max_examples=40)
@given(
    st.floats(0.0, 0.2),
    st.floats(0.0, 0.2),
    st.lists(st.tuples(st.floats(0.5, 5.5), st.floats(0.02, 0.2)), max_size=6),
    st.integers(0, 10**6),
)
def test_chassis_stalls_do_not_slip_the_echo_by_16(out, back, stalls, seed):
    """A stalled chassis applies what queued up at once: the echo then jumps by 16 or more between
    two Status messages, which the round trip's continuity resolves (Eq. D13)."""
    meter, truth = echo_session(out=out, back=back, seed=seed, stalls=tuple((a, a + d) for a, d in stalls))
    assert meter.stats().samples == len(truth)
    assert meter.stats().unmatched == 0


@settings(max_examples=40)
@given(
    st.floats(0.0, 0.1),
    st.floats(0.0, 0.1),
    st.dictionaries(st.integers(0, 6), st.floats(0.02, 0.11), max_size=6),
    st.integers(0, 10**6),
)
def test_host_stalls_that_delay_the_status_keep_the_echo(out, back, stalls, seed):
    """A stalled host stamps a Status late: that sample's round trip grows by the stall, its echo
    does not slip (stalls of up to 110 ms, under the 12 command periods of Eq. D13, 0.8 s apart)."""
    windows = tuple((0.5 + 0.8 * k, 0.5 + 0.8 * k + d) for k, d in sorted(stalls.items()))
    meter, truth = echo_session(out=out, back=back, seed=seed, host_stalls=windows)
    assert meter.stats().samples == len(truth)
    assert meter.stats().unmatched == 0


@settings(max_examples=30)
@given(
    st.floats(0.1, 0.2),
    st.floats(0.0, 0.1),
    st.lists(st.floats(0.13, 0.3), min_size=1, max_size=4),
    st.integers(0, 10**6),
)
def test_a_status_stamped_late_by_a_host_stall_is_at_worst_that_one_sample_a_lap_off(out, back, stalls, seed):
    """A Status a host stall stamped more than 12 command periods late reads as a chassis stall (Eq.
    D13): it is taken for the command nearest the median, 16 periods off when it came more than 8
    periods late. The next Status on time is right again (an echo taken a lap too far is not carried
    on), so the window's median stays the round trip; nothing is left unmatched."""
    windows = tuple((1.0 + 1.2 * k, 1.0 + 1.2 * k + d) for k, d in enumerate(stalls))
    late: list[float] = []
    meter, truth = echo_session(out=out, back=back, seed=seed, host_stalls=windows, laps_off=late)
    assert all(lateness > 0.08 - 0.005 for lateness in late), late  # half a lap, within half a period
    assert meter.stats().unmatched == 0
    assert abs(meter.stats().median - (out + back)) <= 0.005 + 1e-4


@settings(max_examples=20)
@given(st.floats(0.0, 0.07), st.floats(0.0, 0.07))
def test_an_enabled_chassis_without_an_enable_needs_a_round_trip_under_16_periods(out, back):
    meter, truth = echo_session(out=out, back=back, enable_at=None)
    assert meter.stats().samples == len(truth) > 20


@settings(max_examples=40)
@given(
    st.floats(0.001, 0.12),  # (a Version cannot arrive at the instant its request left)
    st.floats(0.0, 0.12),
    st.integers(1, 2),
    st.booleans(),
    st.floats(0.0, 0.003),
    st.integers(0, 10**6),
)
def test_a_lost_enable_is_anchored_by_the_timed_version_request(out, back, lost, ages, jitter, seed):
    """The first one or two ENABLEs lost, the host retrying every 0.25 s: Eq. (D12) from the first
    ENABLE would take a command a lap or two too old for the whole session (0.165 or 0.325 s too
    long); the echoes wait for the timed Version request's round trip and the anchor is the candidate
    nearest it (Eq. D12a). Every sample names the echoed command (asserted per sample)."""
    meter, truth = echo_session(
        out=out, back=back, jitter=jitter, seed=seed, ages=ages, enable_retry=25, lost_enables=lost
    )
    stats = meter.stats()
    assert stats.samples == len(truth) > 20
    assert stats.unmatched == 0
    assert not meter.awaiting_prior
    assert abs(stats.median - (out + back)) <= 0.005 + 2 * jitter + 1e-4


@settings(max_examples=30)
@given(st.floats(0.13, 0.2), st.floats(0.13, 0.2), st.booleans(), st.integers(0, 10**6))
def test_a_round_trip_longer_than_the_enable_retry_is_anchored_by_the_version_request(out, back, ages, seed):
    """Nothing lost, but the round trip (0.26-0.4 s) is longer than the retry period: the host sent
    a second ENABLE before the first one's Status came back, so which one was taken is ambiguous too,
    and the prior settles it."""
    meter, truth = echo_session(out=out, back=back, seed=seed, ages=ages, enable_retry=25)
    assert meter.stats().samples == len(truth) > 20
    assert meter.stats().unmatched == 0


@settings(max_examples=20)
@given(st.floats(0.001, 0.1), st.floats(0.0, 0.1), st.integers(1, 2), st.integers(0, 10**6))
def test_a_lost_version_request_is_sent_again(out, back, lost_requests, seed):
    meter, truth = echo_session(
        out=out, back=back, seed=seed, enable_retry=25, lost_enables=1, lost_requests=lost_requests
    )
    assert meter.stats().samples == len(truth) > 20
    assert meter.stats().unmatched == 0


def test_without_any_answer_the_anchor_is_the_first_enable_as_before():
    """Three requests unanswered: Eq. (D12) from the first ENABLE. Right when the first ENABLE was
    the one taken (a round trip longer than the retry period); a lap or more too long, for every
    sample, when it was lost: the case the prior exists for."""
    meter, truth = echo_session(out=0.15, back=0.15, enable_retry=25, lost_requests=3)
    assert meter.stats().samples == len(truth) > 20
    off: list[float] = []
    got: list[tuple[float, int]] = []
    meter, truth = echo_session(
        out=0.05, back=0.05, enable_retry=25, lost_enables=1, lost_requests=3, laps_off=off, samples=got
    )
    assert len(off) == len(got) > 20  # every sample a lap off
    assert meter.stats().median > 0.1 + 0.16 - 0.01


def test_no_sample_while_the_echo_stands_still():
    meter = RoundTripMeter(window=5)
    for k in range(5):
        meter.sent(0.01 * k, enable=k == 0)
    assert meter.status(0.1, True, 2) is not None
    assert meter.status(0.2, True, 2) is None  # the same command again
    assert meter.status(0.3, False, 2) is None  # not enabled: nothing measured
    assert meter.stats().samples == 1


def test_an_echo_of_a_command_never_sent_is_not_a_sample():
    meter = RoundTripMeter()
    for k in range(3):
        meter.sent(0.01 * k, enable=k == 0)
    assert meter.status(0.05, True, 9) is None  # command 9 was never sent
    assert meter.stats().unmatched == 1
    assert meter.status(0.06, True, 2) is not None  # then the newest candidate


def test_percentile_matches_numpy():
    rng = np.random.default_rng(3)
    for n in (1, 2, 5, 20, 101):
        values = sorted(rng.normal(size=n).tolist())
        for q in (0, 5, 50, 95, 100):
            assert percentile(values, q) == pytest.approx(float(np.percentile(values, q)))
    assert math.isnan(percentile([], 50))


# -- the actuator response ---------------------------------------------------------------------------


def lag_plant(t_cmd: np.ndarray, u: np.ndarray, dead: float, tau: float, t_meas: np.ndarray) -> np.ndarray:
    """Wheel speeds of a first-order lag behind a dead time, integrated at 1 kHz and sampled."""
    h = 0.001
    grid = np.arange(0.0, t_meas[-1] + h, h)
    idx = np.searchsorted(t_cmd, grid - dead, side="right") - 1
    y = np.zeros((len(grid), u.shape[1]))
    a = math.exp(-h / tau)
    for i in range(1, len(grid)):
        ui = u[idx[i - 1]] if idx[i - 1] >= 0 else 0.0
        y[i] = ui + (y[i - 1] - ui) * a
    return y[np.searchsorted(grid, t_meas)]


@settings(max_examples=6)
@given(st.floats(0.0, 0.25), st.floats(0.03, 0.2), st.integers(0, 10**6))
def test_the_fit_finds_the_dead_time_and_the_time_constant(dead, tau, seed):
    rng = np.random.default_rng(seed)
    t_cmd = np.arange(0.0, 12.0, 0.01)
    v = 0.6 + 0.3 * np.sign(np.sin(1.1 * t_cmd))
    w = 0.8 * np.sin(0.7 * t_cmd) + 0.5 * np.sign(np.sin(2.3 * t_cmd))
    u = np.stack(wheel_commands(v, w, 0.6), axis=1)
    t_meas = np.arange(0.005, 12.0, 0.01) + rng.uniform(0, 0.002, size=1200)
    y = lag_plant(t_cmd, u, dead, tau, t_meas) + rng.normal(0, 0.01, size=(1200, 2))
    fit = fit_actuator_response(t_cmd, u, t_meas, y)
    assert fit is not None
    assert fit.dead_time == pytest.approx(dead, abs=0.011)
    assert fit.time_constant == pytest.approx(tau, abs=0.011)
    assert fit.explained > 0.95


def test_no_fit_without_motion_or_data():
    t = np.arange(0.0, 5.0, 0.01)
    zero = np.zeros((len(t), 2))
    assert fit_actuator_response(t, zero, t, zero) is None
    assert fit_actuator_response(t[:10], zero[:10], t[:10], zero[:10] + 1) is None
    assert fit_actuator_response(t[:0], zero[:0], t, zero) is None


# ---- the chassis' command age (SPEC.md 8.4, Eq. D19) ----------------------------------------------


@settings(max_examples=40)
@given(st.floats(0.0, 0.25), st.floats(0.0, 0.25), st.floats(0.0, 0.004), st.integers(0, 10**6))
def test_with_the_command_age_every_sample_is_the_round_trip_within_half_a_millisecond(
    out, back, jitter, seed
):
    """The same sessions as the echo alone, with the age: every sample is the true round trip within
    the age's rounding (asserted per sample in echo_session), none is dropped, and the median is
    both ways within that plus each way's jitter, where the echo alone is off by up to half a period."""
    meter, truth = echo_session(out=out, back=back, jitter=jitter, seed=seed, ages=True)
    stats = meter.stats()
    assert stats.samples == len(truth) > 20
    assert (stats.unmatched, stats.rejected, stats.echo_only) == (0, 0, 0)
    assert (
        0.0 - 0.5 * AGE_RESOLUTION <= stats.median - (out + back) <= 0.5 * AGE_RESOLUTION + 2 * jitter + 1e-9
    )


@settings(max_examples=20)
@given(
    st.floats(0.0, 0.2),
    st.floats(0.0, 0.2),
    st.lists(st.tuples(st.floats(0.5, 5.5), st.floats(0.02, 0.2)), max_size=6),
    st.integers(0, 10**6),
)
def test_with_the_age_chassis_stalls_still_do_not_slip_the_echo(out, back, stalls, seed):
    """Eq. (D13) unwraps on the age-based samples as on the bracket's middles: a stalled chassis'
    jump of 16 or more is read right; a command taken in late is a sample as long as its age says."""
    meter, truth = echo_session(
        out=out, back=back, seed=seed, stalls=tuple((a, a + d) for a, d in stalls), ages=True
    )
    assert meter.stats().samples == len(truth)
    assert (meter.stats().unmatched, meter.stats().rejected) == (0, 0)


def _sent(meter: RoundTripMeter, n: int, period: float = 0.01) -> None:
    for k in range(n):
        meter.sent(period * k, enable=k == 0)


def test_an_unknown_age_is_the_bracket_middle_exactly_as_before():
    """A 1.1 chassis (age None): the samples are those of the echo alone, bit for bit."""
    with_none, without = RoundTripMeter(), RoundTripMeter()
    _sent(with_none, 40)
    _sent(without, 40)
    for j, counter in enumerate((3, 8, 13, 2)):
        t = 0.13 + 0.05 * j
        a = with_none.status(t, True, counter, None)
        b = without.status(t, True, counter)
        assert a == b and a is not None and a.age is None
    assert with_none.stats() == without.stats() and with_none.stats().echo_only == 4


def test_the_age_quantisation_bounds_the_bracket_check():
    """Command 3 sent at 30 ms, 4 at 40 ms, the Status at 100 ms: the bracket is (60, 70] ms. An age
    down to 0 within the age's rounding (0.5 ms), and up to the period plus one more period for the
    next command's way out (it may reach the chassis later than its send spacing says) plus the
    rounding, is a sample; beyond that the chassis and the host disagree: dropped and counted, the
    unwrapping kept."""
    cases = [(0.0, True), (-0.0005, True), (0.0100, True), (0.0150, True), (0.0204, True), (0.0206, False)]
    for age, kept in cases + [(0.025, False)]:
        meter = RoundTripMeter()
        _sent(meter, 10)
        got = meter.status(0.1, True, 3, age if age >= 0 else 0.0)
        if age < 0:  # an age of 0 against a send time 0.5 ms later: the upper end within rounding
            meter = RoundTripMeter()
            _sent(meter, 10)
            got = meter.status(0.1 - 0.0005, True, 3, 0.0)
        assert (got is not None) == kept, age
        assert meter.stats().rejected == (0 if kept else 1)
        if got is not None:
            assert got.age is not None and got.seconds == pytest.approx((got.t - 0.03) - got.age, abs=1e-15)


def test_an_age_inconsistent_with_the_bracket_is_dropped_and_the_next_is_taken():
    meter = RoundTripMeter()
    _sent(meter, 30)
    assert meter.status(0.10, True, 3, 0.025) is None  # 25 ms held, but command 4 went 10 ms later
    assert meter.stats().rejected == 1 and meter.stats().samples == 0
    assert meter.last_rejected is not None and meter.last_rejected.index == 3
    got = meter.status(0.15, True, 8, 0.004)  # the next Status: command 8, right
    assert got is not None and got.index == 8 and got.seconds == pytest.approx(0.15 - 0.08 - 0.004)
    assert meter.status(0.15, True, 8, 0.004) is None  # the same echo again: no sample, no rejection
    assert meter.stats().rejected == 1

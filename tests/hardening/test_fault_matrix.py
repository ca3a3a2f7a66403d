"""The fault matrix, end to end: ``orchard-hil run`` against ``python3 -m emulator`` in separate
processes over real ptys, one fault per test; two rows whose faults act on different wires (the
chassis link's 10 % drop, one forged GGA on the GNSS port) share one session (:func:`drop_and_jump`),
each asserted where its fault acted.

Already covered in ``tests/e2e/test_run_e2e.py`` (not repeated here): Ctrl-C
(``test_ctrl_c_ramps_to_zero_disables_and_closes_the_log``), SIGKILL of the host
(``test_kill_9_of_the_host_stops_the_wheels_within_the_watchdog_and_the_log_reads``), a 3 s disconnect
with ``--on-fault wait`` (``test_emulator_disconnect_stops_the_host_which_reconnects``) and a GNSS
outage stopped for (``test_gnss_outage_stops_when_configured_to``). A GNSS outage ridden out on dead
reckoning is the 10 s one here (it also holds every check of the 3 s one it replaced: DEGRADED for
GNSS, then the end of the trajectory, exit 0).

Every test here checks, besides its own expectation: the host never crashed (no traceback, exit
code 0 or 1), the session log reads back, and no stale or non-finite command went on the wire
(:func:`check_commands`). Runs end early with SIGINT once the behaviour is shown. Timing is
asserted on the emulator's truth and the host's log (aligned on the monotonic clock), with
margins for this machine's stalls (10-140 ms).
"""

from __future__ import annotations

import math
import re
import signal
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TypedDict

import numpy as np
import pymap3d
import pytest
from procs import CONFIGS, FAULTS_FROM_HOST, Proc, emulator, faults_t0, host
from pynmeagps import NMEAReader
from pynmeagps.nmeahelpers import calc_checksum
from test_run_e2e import sent_messages, supervisor_states, truth_after, wait_until

from orchard_hil.config import load_host_config
from orchard_hil.log import read_session
from protocols import codec
from protocols.messages import Control, ControlAction, DriveCommand

pytestmark = [pytest.mark.e2e, pytest.mark.realtime]

SCENARIO = CONFIGS / "ci_short.toml"
CFG, _ = load_host_config(SCENARIO)
STALL = 0.5  # [s] margin for this machine's stalls, added to every timing bound
#: the chassis watchdog (0.25 s) + a ramp from the fastest wheel (1.6 m/s at 6 m/s^2) + motor lag
CHASSIS_STOP = 0.25 + 1.6 / 6.0 + 0.3  # [s]


_SUMMARY = re.compile(r"(\w+)=(\d+)")


def emulator_counts(lines: list[str]) -> dict[str, int]:
    """The ``name=count`` pairs of the emulator's one-line summary (stderr, printed on exit)."""
    for line in reversed(lines):
        if line.startswith("emulator: ran"):
            return {k: int(v) for k, v in _SUMMARY.findall(line)}
    raise AssertionError(f"no emulator summary on its stderr: {lines[-5:]}")


# -- reading a session back ---------------------------------------------------------------------------


def quantized(v: float, w: float) -> DriveCommand:
    """``DriveCommand(v, w)`` as it reads back after the wire's quantisation."""
    message = codec.decode(*codec.encode(DriveCommand(v, w), 0))[0]
    assert isinstance(message, DriveCommand)
    return message


def tick_commands(session) -> list[tuple[int, float, float]]:
    """(log time [ns], v, w) of every tick's command, in tick order."""
    return [(m.t_ns, m.payload["v"], m.payload["w"]) for m in session.iter_messages("/control/command")]


def is_subsequence(sent: list, computed: list) -> bool:
    it = iter(computed)
    return all(any(s == c for c in it) for s in sent)


def test_the_wire_check_catches_a_repeated_or_foreign_frame():
    a, b, c = quantized(0.1, 0.0), quantized(0.2, 0.1), quantized(0.3, -0.1)
    assert is_subsequence([a, c], [a, b, c]) and is_subsequence([], [a])
    assert not is_subsequence([a, a], [a, b, c])  # sent twice, computed once: stale
    assert not is_subsequence([b, a], [a, b, c])  # out of its tick's order
    assert not is_subsequence([quantized(0.25, 0.0)], [a, b, c])  # no tick computed it
    assert quantized(0.1234567, -0.3333333) != DriveCommand(0.1234567, -0.3333333)  # compared as on the wire


class SentCommands(TypedDict):
    drive: int  # drive frames
    disable: int  # DISABLE frames
    last: tuple[float, float]  # (v, w) of the last drive command


def check_commands(session) -> SentCommands:
    """No stale or non-finite command reached the wire; returns what was sent, by kind.

    * every drive frame decoded from ``/raw/chassis/tx`` is finite and within the host limits;
    * in order, they are the commands the ticks computed (a subsequence: frames a vanished port did
      not take are missing, none is repeated or sent out of its tick);
    * once the supervisor stops, |v| and |w| never grow; in FAULT every tick's command is zero.

    Returns the number of drive frames, of DISABLE frames, and the last drive command sent.
    """
    sent = sent_messages(session)
    drives = [m for m in sent if isinstance(m, DriveCommand)]
    assert drives, "no drive command on the wire"
    lim = CFG.limits
    assert all(math.isfinite(m.v) and math.isfinite(m.w) for m in drives)
    assert all(abs(m.v) <= lim.v_max + 1e-3 and abs(m.w) <= lim.w_max + 1e-3 for m in drives)
    ticks = tick_commands(session)
    while drives and (drives[-1].v, drives[-1].w) == (0.0, 0.0):
        drives.pop()  # the session's closing zeros (after the last tick)
    assert is_subsequence(drives, [quantized(v, w) for _, v, w in ticks]), (
        "a frame on the wire no tick computed"
    )
    t0 = int(session.metadata["clock"]["unix_t0_ns"])
    stops = [t0 + int(t * 1e9) for t, s, _ in supervisor_states(session) if s in ("stopping", "fault")]
    faults = [t0 + int(t * 1e9) for t, s, _ in supervisor_states(session) if s == "fault"]
    if stops:
        after = [(abs(v), abs(w)) for t, v, w in ticks if t >= stops[0] - 1_000_000]
        assert all(b[0] <= a[0] + 1e-9 and b[1] <= a[1] + 1e-9 for a, b in zip(after, after[1:])), (
            "a command grew after the stop began"
        )
    if faults:
        assert all((v, w) == (0.0, 0.0) for t, v, w in ticks if t >= faults[0] - 1_000_000), (
            "a non-zero command in FAULT"
        )
    last = [m for m in sent if isinstance(m, DriveCommand)][-1]
    return {
        "drive": len([m for m in sent if isinstance(m, DriveCommand)]),
        "disable": sent.count(Control(ControlAction.DISABLE)),
        "last": (last.v, last.w),
    }


def check_host_survived(h, code: int) -> None:
    assert code in (0, 1), (code, h.err[-10:])
    assert not any("Traceback" in line for line in h.err), "\n".join(h.err)


def session_seconds(session, t_ns: int) -> float:
    return (t_ns - int(session.metadata["clock"]["unix_t0_ns"])) / 1e9


def tracked_seconds(log: Path) -> float | None:
    """Seconds of tracking the (live) session log holds; None before tracking."""
    try:
        s = read_session(log)
    except Exception:  # the file is being created
        return None
    start = next(
        (m.t_ns for m in s.iter_messages("/supervisor/state") if m.payload["state"] == "tracking"), None
    )
    if start is None:
        return None
    last = max((m.t_ns for m in s.iter_messages("/control/tracking")), default=start)
    return (last - start) / 1e9


def wait_tracked(log: Path, seconds: float, timeout: float) -> None:
    """Block until the (live) session log holds ``seconds`` of tracking. Each look reads the whole log
    (0.1-0.3 s of CPU), so the next look is when the tracking still missing could be there (0.1-1 s
    later), not every 50 ms: that would take a core from the host and the emulator under test."""
    deadline = time.monotonic() + timeout
    while True:
        got = tracked_seconds(log)
        if got is not None and got >= seconds:
            return
        if time.monotonic() > deadline:
            raise TimeoutError(f"{seconds} s of tracking in {log} within {timeout} s (logged: {got})")
        time.sleep(min(max(seconds - (got or 0.0), 0.1), 1.0))


def estimate_error(session, truth_session, since_unix_ns: int) -> np.ndarray:
    """|estimated - true| position [m] of every ``/estimate/state`` record after ``since_unix_ns``."""
    offset = int(session.metadata["clock"]["monotonic_t0_ns"]) - int(session.metadata["clock"]["unix_t0_ns"])
    truth = np.array(
        [
            (m.payload["t_mono_ns"], m.payload["x"], m.payload["y"])
            for m in truth_session.iter_messages("/truth")
        ]
    )
    est = np.array(
        [
            (m.t_ns + offset, m.payload["x"], m.payload["y"])
            for m in session.iter_messages("/estimate/state")
            if m.t_ns >= since_unix_ns and m.payload["x"] is not None
        ]
    )
    est = est[(est[:, 0] >= truth[0, 0]) & (est[:, 0] <= truth[-1, 0])]
    return np.hypot(
        est[:, 1] - np.interp(est[:, 0], truth[:, 0], truth[:, 1]),
        est[:, 2] - np.interp(est[:, 0], truth[:, 0], truth[:, 2]),
    )


def report(case: str, observed: str) -> None:
    """The observed figures of a case, one line (shown with ``pytest -s``; docs/HARDENING.md)."""
    print(f"\nfault matrix | {case} | {observed}")


def mono_of_session(session, t: float) -> int:
    """The monotonic time [ns] of session time ``t`` [s] (the truth file's clock)."""
    return int(session.metadata["clock"]["monotonic_t0_ns"]) + int(t * 1e9)


def world_time_of(truth: list[dict], t_ns: int) -> float:
    """The emulator's own time [s] at monotonic ``t_ns``: its truth record nearest before."""
    before = [r for r in truth if r["t_ns"] <= t_ns]
    return before[-1]["t"] if before else truth[0]["t"]


def run_with_operator_stop(tmp: Path, emu_args: tuple[str, ...], tracked: float) -> tuple:
    """Emulator with ``emu_args``, host tracking for ``tracked`` [s], then SIGINT.

    Returns (exit code, JSON summary, session, host proc, emulator proc)."""
    with emulator(tmp, SCENARIO, *emu_args) as (emu, ports), host(tmp, SCENARIO, ports) as h:
        h.wait_for("-> tracking", 60)
        wait_tracked(tmp / "session.mcap", tracked, 60)
        h.signal(signal.SIGINT)
        code = h.wait(30)
    emu.wait_for("emulator: ran", 10)
    return code, h.summary(), read_session(tmp / "session.mcap"), h, emu


def assert_tracked_to_the_operator_stop(summary, session) -> list[str]:
    """TRACKING (DEGRADED at most for moments) until Ctrl-C, then STOPPING -> STOPPED; the chassis
    left with a zero command and DISABLE."""
    states = [s for _, s, _ in supervisor_states(session)]
    assert summary["end_state"] == "stopped" and "operator stop" in summary["reason"], states
    assert "fault" not in states and states[0] == "tracking" and states[-2:] == ["stopping", "stopped"], (
        states
    )
    sent = check_commands(session)
    assert sent["last"] == (0.0, 0.0) and sent["disable"] >= 1, sent
    return states


def degraded_fraction(session) -> float:
    """Fraction of the tracking phase spent DEGRADED."""
    states = supervisor_states(session)
    end = next(t for t, s, _ in states if s == "stopping")
    start = next(t for t, s, _ in states if s == "tracking")
    degraded = 0.0
    for (t, s, _), (t_next, _, _) in zip(states, states[1:]):
        if s == "degraded":
            degraded += min(t_next, end) - t
    return degraded / (end - start)


def degraded_transitions(session) -> str:
    """The supervisor's transitions into and out of DEGRADED with their reasons (a failure's message:
    the run's temporary directory is gone by the time anyone reads it)."""
    states = supervisor_states(session)
    rows = [f"{t:.2f} s {s}: {why}" for t, s, why in states if s in ("degraded", "tracking", "stopping")]
    return "; ".join(rows[:12]) + (f"; ... {len(rows) - 12} more" if len(rows) > 12 else "")


# -- the matrix ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class DropAndJumpRun:
    """One session carrying two rows of the matrix, each in its own part of it: ``--drop 0.1`` on the
    chassis link from start to stop, and one GGA moved 1 m north on the GNSS port (another wire) after
    3 s of tracking, then 2 s more (and at least the 6 s of tracking the drop row needs)."""

    code: int
    summary: dict
    session: object
    host: Proc
    emulator: Proc
    truth: Path  # the emulator's truth file
    armed_ns: int  # [ns, unix] when the cable was told to forge the next GGA


@pytest.fixture(scope="module")
def drop_and_jump(tmp_path_factory, module_cable_factory) -> DropAndJumpRun:
    """The drop row and the GNSS jump row share one emulator + host pair: the faults are on different
    wires (the chassis link, the GNSS port), and each row's figures are read where its fault acted:
    the drop's over the whole tracking, the jump's in the tick of the forged fix and the 2 s after it
    (as in a session of its own, which stopped 2 s after the jump)."""
    tmp = tmp_path_factory.mktemp("drop_and_jump")
    state = {"armed": False, "forged": 0}

    def edit(line: bytes) -> bytes:
        if state["armed"] and b"GGA," in line[:8]:
            state["armed"] = False
            state["forged"] += 1
            return shift_gga(line, 1.0)
        return line

    log = tmp / "session.mcap"
    with emulator(tmp, SCENARIO, "--drop", "0.1") as (emu, ports):
        cable = module_cable_factory(ports["gnss serial"], tmp / "ttyGNSS", edit)
        with host(tmp, SCENARIO, dict(ports, **{"gnss serial": str(cable.name)})) as h:
            h.wait_for("-> tracking", 60)
            wait_tracked(log, 3.0, 60)
            armed_ns = time.time_ns()
            state["armed"] = True
            wait_until(lambda: state["forged"] == 1, 30, "the forged fix")
            forged_at = tracked_seconds(log) or 3.0
            wait_tracked(log, max(6.0, forged_at + 2.0), 30)  # then 2 s more
            h.signal(signal.SIGINT)
            code = h.wait(30)
    emu.wait_for("emulator: ran", 10)
    return DropAndJumpRun(
        code=code,
        summary=h.summary(),
        session=read_session(log),
        host=h,
        emulator=emu,
        truth=tmp / "truth.mcap",
        armed_ns=armed_ns,
    )


def test_frame_drop_10_percent_is_tracked_through(drop_and_jump):
    """``--drop 0.1``: one frame in ten lost, each direction, independently.

    Expected: the host keeps TRACKING (a 0.1 s telemetry gap would need ~10 losses in a row of both
    odometry and IMU, so DEGRADED only for moments); the lost telemetry shows as E2E ``lost``
    verdicts, nothing is rejected; the chassis misses a tenth of the drive commands without its
    0.25 s watchdog firing; Ctrl-C then ramps to rest and disables as usual (exit 0).
    (The session also carries the GNSS jump row: :func:`drop_and_jump`.)
    """
    run = drop_and_jump
    code, summary, session, h, emu = run.code, run.summary, run.session, run.host, run.emulator
    check_host_survived(h, code)
    assert code == 0
    assert_tracked_to_the_operator_stop(summary, session)
    e2e = summary["link"]["e2e"]
    ok, lost = e2e.get("ok", 0), e2e.get("lost", 0)
    assert 0.05 < lost / (ok + lost) < 0.15, e2e  # ~0.1 of the frames after each kept one
    assert summary["link"]["rejected"] == {}
    counts = emulator_counts(emu.err)
    assert counts["fault_dropped"] > 0 and counts.get("firmware_watchdog_trips", 0) == 0, counts
    degraded = degraded_fraction(session)
    assert degraded < 0.1, degraded_transitions(session)
    report(
        "drop 10%",
        f"lost {lost / (ok + lost):.3f} of host rx (e2e {e2e}), chassis dropped {counts['fault_dropped']}, "
        f"watchdog trips 0, degraded {degraded:.3f} of tracking, exit {code}",
    )


def test_bit_errors_at_1e_3_are_rejected_by_the_crc_and_never_acted_on(tmp_path):
    """Bit error rate 1e-3 on the wire, both directions.

    The emulator's ``--corrupt`` is the chance per byte of one flipped bit; a byte of 8 bits at a
    bit error rate p is hit with 1 - (1 - p)^8 = 7.97e-3 (two flips in one byte, 2.8e-5, are
    left out). Expected: damaged frames are rejected on both sides (host: framing/CRC counters;
    chassis: ``rx_rejected_*``) and never acted on: every odometry value the host logged is within
    what the wheels can do; the host keeps TRACKING and stops on Ctrl-C (exit 0).
    """
    per_byte = 1 - (1 - 1e-3) ** 8
    code, summary, session, h, emu = run_with_operator_stop(tmp_path, ("--corrupt", f"{per_byte:.6g}"), 6.0)
    check_host_survived(h, code)
    assert code == 0
    assert_tracked_to_the_operator_stop(summary, session)
    rejected = summary["link"]["rejected"]
    assert sum(rejected.values()) > 0, summary["link"]
    counts = emulator_counts(emu.err)
    assert counts.get("fault_corrupted", 0) > 0
    assert sum(v for k, v in counts.items() if k.startswith("rx_rejected_")) > 0, counts
    max_wheel = 1.6 + 0.1  # [m/s] emulator max_wheel_speed + encoder quantisation
    odo = [m.payload for m in session.iter_messages("/chassis/odometry")]
    assert odo and all(abs(p["v_left"]) <= max_wheel and abs(p["v_right"]) <= max_wheel for p in odo)
    degraded = degraded_fraction(session)
    assert degraded < 0.1, degraded_transitions(session)
    chassis_rejected = {k: v for k, v in counts.items() if k.startswith("rx_rejected_")}
    report(
        "bit errors 1e-3",
        f"--corrupt {per_byte:.4g}; host rejected {rejected} of {summary['link']['frames_in']} in, "
        f"e2e {summary['link']['e2e']}; chassis {chassis_rejected}, corrupted frames "
        f"{counts['fault_corrupted']}; "
        f"degraded {degraded:.3f}, exit {code}",
    )


def test_50_ms_latency_each_way_still_tracks(tmp_path):
    """``--latency 0.05``: every chassis frame 50 ms late, each way (a 100 ms round trip).

    Expected: telemetry arrives steadily (only late), so the supervisor stays TRACKING (its
    telemetry age is measured from arrival); the controller keeps the delayed plant on the path,
    the lateral tracking error RMS after the transient (the offset from the reference point of each
    instant, which is no smaller than the distance to the path) within the scenario's cross-track
    bound (0.10 m); Ctrl-C
    stops it as usual (exit 0). No frame is lost or rejected. The heading error is reported, not
    bounded: with the 100 ms round trip on top of the 80 ms motor lag the inner loop oscillates
    (observed heading RMS ~0.36 rad against the [check] bound of 0.20 rad; see docs/HARDENING.md).
    """
    code, summary, session, h, emu = run_with_operator_stop(tmp_path, ("--latency", "0.05"), 8.0)
    check_host_survived(h, code)
    assert code == 0
    assert_tracked_to_the_operator_stop(summary, session)
    assert summary["link"]["rejected"] == {} and summary["link"]["e2e"].get("lost", 0) <= 3, summary["link"]
    assert summary["tracking"]["tracking error RMS [m]"] < CFG.check.max_cross_track_rms, summary["tracking"]
    degraded = degraded_fraction(session)
    assert degraded < 0.1, degraded_transitions(session)
    # the round trip from the chassis' command age (docs/CONTROL_LAW.md Eq. D19): every sample has
    # one (none from the echo alone), the bracket check drops at most a few
    delay = summary["delay"]
    samples = delay["round-trip samples"]
    assert samples >= 40 and "round trips from the echo alone" not in delay, delay
    assert delay.get("round trips dropped by the bracket check", 0) <= 0.05 * samples, delay
    report(
        "latency 50 ms",
        f"tracking error RMS {summary['tracking']['tracking error RMS [m]']:.4f} m, heading RMS "
        f"{summary['tracking']['heading error RMS [rad]']:.4f} rad, degraded {degraded:.3f}, round trip "
        f"p50 {delay['command round trip p50 [ms]']:.1f} ms (2L + T_e = 102 ms) over {samples:.0f} samples, "
        f"{delay.get('round trips dropped by the bracket check', 0):.0f} dropped, exit {code}",
    )


def test_2_s_disconnect_stops_the_host_in_fault_and_the_chassis_on_its_watchdog(tmp_path):
    """``--disconnect 8:10``: the chassis link silent both ways for 2 s, from 8 s after the host's
    first frame (``--faults-from host``: a host slow to start on a loaded machine still meets it).

    Expected: the host stops (STOPPING) within telemetry_stop_after (0.5 s) of the last
    telemetry, ramps its command to zero and ends in FAULT (exit 1, ``--on-fault exit``). The
    chassis hears none of that: its watchdog stops the wheels within 0.25 s + its ramp; it ends at
    rest. The disconnect shows in the host's E2E verdicts (``lost``) only if the host still
    listens when the link returns.
    """
    truth_path = tmp_path / "truth.mcap"
    with (
        emulator(tmp_path, SCENARIO, "--disconnect", "8:10", *FAULTS_FROM_HOST) as (emu, ports),
        host(tmp_path, SCENARIO, ports) as h,
    ):
        h.wait_for("-> tracking", 60)
        cut = 8.0 + faults_t0(emu)  # [s] emulator time the link went silent
        code = h.wait(60)
        wait_until(
            lambda: truth_after(truth_path, 0)[-1]["t"] > cut + 3.0,
            30,
            "the emulator past the disconnect",
            0.25,
        )
        truth = truth_after(truth_path, 0)
    check_host_survived(h, code)
    summary = h.summary()
    assert code == 1 and summary["end_state"] == "fault" and "telemetry silent" in summary["reason"], summary
    session = read_session(tmp_path / "session.mcap")
    states = supervisor_states(session)
    track = next(t for t, s, _ in states if s == "tracking")
    stop_t, _, stop_reason = next(x for x in states if x[1] == "stopping")
    assert world_time_of(truth, mono_of_session(session, track)) < cut, "tracking began after the disconnect"
    odo = [m.t_ns for m in session.iter_messages("/chassis/odometry")]
    last_telemetry = session_seconds(session, odo[-1])
    assert 0.5 <= stop_t - last_telemetry <= 0.5 + STALL, (stop_t, last_telemetry, stop_reason)
    start = next(r for r in truth if r["t"] >= cut)
    moving = [r for r in truth if r["t"] >= cut and abs(r["v_left"]) + abs(r["v_right"]) > 1e-3]
    assert start["v"] > 0.05, "the robot was moving when the link went silent"
    stopped_after = (moving[-1]["t"] - cut) if moving else 0.0
    assert stopped_after < CHASSIS_STOP + STALL, f"wheels turned {stopped_after:.2f} s into the disconnect"
    assert abs(truth[-1]["v_left"]) + abs(truth[-1]["v_right"]) < 1e-3
    assert check_commands(session)["last"] == (0.0, 0.0)  # sent, though the silent line lost it
    report(
        "disconnect 2 s",
        f"host stopping {stop_t - last_telemetry:.2f} s after the last telemetry ({stop_reason}), "
        f"end {summary['end_state']}, exit {code}; wheels at rest {stopped_after:.2f} s into the disconnect",
    )


def stalled_into_the_watchdog(summary: dict, log) -> bool:
    """True when a run ended because this machine stalled the host and the emulator together past the
    chassis watchdog (0.25 s without a command: the chassis is right to stop). Only then may a long
    run be tried once more: the behaviour under test is the fault, not the machine's stalls."""
    if summary.get("end_state") != "fault" or "watchdog" not in summary.get("reason", ""):
        return False
    periods = [m.payload["period"] for m in read_session(log).iter_messages("/loop/timing")]
    return max(periods, default=0.0) >= 0.1


def test_10_s_gnss_outage_is_ridden_out_on_dead_reckoning_with_an_honest_sigma(tmp_path):
    """``--gnss-outage 7:17``: the receiver silent for 10 s, from 7 s after the host's first frame.

    Expected (``on_gnss_loss = "dead_reckon"``): DEGRADED ("GNSS stale") at half speed for about
    the outage, on wheels and gyro alone; the position std grows but stays under max_sigma_xy
    (0.5 m), and it is honest: the estimate stays within 3 sigma of the emulator's truth (plus the
    lag of a 140 ms stall); TRACKING again when fixes return, then the end of the trajectory, exit 0.
    """
    for attempt in range(2):
        run_dir = tmp_path / f"attempt{attempt}"
        run_dir.mkdir()
        with (
            emulator(run_dir, SCENARIO, "--gnss-outage", "7:17", *FAULTS_FROM_HOST) as (emu, ports),
            host(run_dir, SCENARIO, ports) as h,
        ):
            code = h.wait(120)
        check_host_survived(h, code)
        summary = h.summary()
        if not stalled_into_the_watchdog(summary, run_dir / "session.mcap"):
            break
    assert code == 0 and summary["end_state"] == "stopped" and "end of trajectory" in summary["reason"], (
        summary
    )
    tmp_path = run_dir
    session = read_session(tmp_path / "session.mcap")
    states = supervisor_states(session)
    start = next(t for t, s, r in states if s == "degraded" and "GNSS" in r)
    end = next(t for t, s, r in states if t > start and s == "tracking")
    assert 10.0 - 1.5 < end - start < 10.0 + STALL, states  # fixes are stale after position_timeout (1 s)
    u0 = int(session.metadata["clock"]["unix_t0_ns"])
    quality = np.array(
        [
            (m.t_ns, m.payload["sigma_xy"])
            for m in session.iter_messages("/estimate/quality")
            if start <= (m.t_ns - u0) / 1e9 <= end
        ],
        dtype=float,
    )
    assert quality[:, 1].max() < CFG.supervisor.max_sigma_xy
    since = u0 + int(start * 1e9)
    err = estimate_error(session, read_session(tmp_path / "truth.mcap"), since)
    est_t = np.array(
        [
            m.t_ns
            for m in session.iter_messages("/estimate/state")
            if m.t_ns >= since and m.payload["x"] is not None
        ],
        dtype=float,
    )[: len(err)]
    inside = est_t <= u0 + end * 1e9
    sigma = np.interp(est_t[inside], quality[:, 0], quality[:, 1])
    assert np.all(err[inside] < 3.0 * sigma + 0.11), float((err[inside] / sigma).max())
    sent = check_commands(session)
    assert sent["last"] == (0.0, 0.0) and sent["disable"] >= 1
    report(
        "GNSS outage 10 s",
        f"DEGRADED {end - start:.2f} s, sigma_xy max {quality[:, 1].max():.3f} m, estimate error vs "
        f"truth max {err[inside].max():.3f} m ({(err[inside] / sigma).max():.2f} sigma), end of trajectory, "
        f"exit {code}",
    )


def shift_gga(line: bytes, north: float) -> bytes:
    """A GGA sentence moved ``north`` [m]: the latitude field rewritten, the checksum recomputed."""
    body, _, _ = line.decode("ascii").strip().lstrip("$").partition("*")
    f = body.split(",")
    lat = (int(f[2][:2]) + float(f[2][2:]) / 60.0) * (1 if f[3] == "N" else -1)
    lon = (int(f[4][:3]) + float(f[4][3:]) / 60.0) * (1 if f[5] == "E" else -1)
    lat2, _, _ = pymap3d.enu2geodetic(0.0, north, 0.0, lat, lon, float(f[9]))
    decimals = len(f[2].partition(".")[2])
    minutes = (abs(lat2) - int(abs(lat2))) * 60.0
    f[2] = f"{int(abs(lat2)):02d}{minutes:0{3 + decimals}.{decimals}f}"
    body = ",".join(f)
    return f"${body}*{calc_checksum(body)}\r\n".encode("ascii")


def test_shift_gga_moves_the_fix_by_the_distance_asked():
    body = "GNGGA,080001.00,4418.3672000,N,08603.2934000,E,4,18,0.7,450.000,M,0.0,M,1.0,0000"
    line = f"${body}*{calc_checksum(body)}\r\n".encode()
    a, b = NMEAReader.parse(line), NMEAReader.parse(shift_gga(line, 1.0))
    e, n, _ = pymap3d.geodetic2enu(b.lat, b.lon, 450.0, a.lat, a.lon, 450.0)
    assert abs(n - 1.0) < 0.002 and abs(e) < 1e-6


def test_gnss_jumping_1_m_for_one_fix_is_rejected_by_the_gate(drop_and_jump):
    """One GGA moved 1 m north on its way to the host (a pty cable on the GNSS port rewrites it).

    The emulator has no jump fault (requested in the report); the forged sentence goes through the
    real NMEA path (pty, pynmeagps, the estimator's gate) with a valid checksum. Expected: the EKF's
    innovation gate rejects that one fix (1 m against sigma 0.02 m): the ``gnss`` rejection count
    goes up by one in the tick that receives it; that tick moves the estimate by its own motion only
    (within 2 cm), it stays near the emulator's truth through the jump; and the
    robot keeps TRACKING to the operator's stop (exit 0).
    """
    run = drop_and_jump
    code, session, h, armed_ns = run.code, run.session, run.host, run.armed_ns
    check_host_survived(h, code)
    assert code == 0
    assert_tracked_to_the_operator_stop(run.summary, session)
    fixes = [
        (m.t_ns, m.payload["latitude"], m.payload["longitude"]) for m in session.iter_messages("/gnss/fix")
    ]
    # each fix against the straight line through its neighbours (the robot's own motion taken out,
    # also when a stall has coalesced fixes): the forged one stands 1 m north of it
    jumped = []
    for a, b, c in zip(fixes, fixes[1:], fixes[2:]):
        u = (b[0] - a[0]) / max(c[0] - a[0], 1)
        east_c, north_c, _ = pymap3d.geodetic2enu(c[1], c[2], 0.0, a[1], a[2], 0.0)
        east_b, north_b, _ = pymap3d.geodetic2enu(b[1], b[2], 0.0, a[1], a[2], 0.0)
        if 0.8 < north_b - u * north_c < 1.2 and abs(east_b - u * east_c) < 0.2:
            jumped.append(b[0])
    assert len(jumped) == 1, f"exactly one fix 1 m north of its neighbours' line, got {len(jumped)}"
    quality = [
        (m.t_ns, m.payload["rejections"].get("gnss", 0)) for m in session.iter_messages("/estimate/quality")
    ]
    before = [r for t, r in quality if t < jumped[0]][-1]
    at = next(r for t, r in quality if t >= jumped[0])
    assert at - before == 1, (before, at)  # that fix, in the tick that received it
    after = quality[-1][1]
    # the tick that took the forged fix moved the estimate as its own motion did, not towards the fix
    est = [(m.t_ns, m.payload) for m in session.iter_messages("/estimate/state")]
    k = next(i for i, (t, _) in enumerate(est) if t >= jumped[0])
    (ta, a), (tb, b) = est[k - 1], est[k]
    dt = (tb - ta) / 1e9
    excess = math.hypot(
        b["x"] - a["x"] - a["v"] * dt * math.cos(a["theta"]),
        b["y"] - a["y"] - a["v"] * dt * math.sin(a["theta"]),
    )
    assert excess < 0.02, excess
    # and against the emulator's truth, from before the jump to the stop (a stall of 140 ms at
    # 0.8 m/s is 0.11 m of lag, hence the margin)
    err = estimate_error(session, read_session(run.truth), armed_ns - 500_000_000)
    assert err.max() < 0.15, err.max()
    report(
        "GNSS jump 1 m",
        f"the forged fix rejected in its tick (gnss rejections in the run: {after}), step beyond "
        f"its motion in that tick {excess * 1e3:.1f} mm, estimate error vs truth max {err.max():.3f} m / "
        f"median {np.median(err):.3f} m",
    )


def test_chassis_reboot_mid_run_faults_at_once_and_the_chassis_ends_idle(tmp_path):
    """``--reboot-at 8``: the chassis restarts mid-run (0.3 s silent, then IDLE with REBOOTED,
    its rolling counters from zero).

    Expected: when the chassis reports it left ENABLED ("it rebooted") the host goes to FAULT at
    once (zero command, no ramp: the chassis brakes itself), sends DISABLE and exits 1. The restart
    shows in the host's E2E verdicts (the counters restarted) and in the last Status (IDLE,
    REBOOTED). The chassis ends idle and at rest.
    """
    truth_path = tmp_path / "truth.mcap"
    with (
        emulator(tmp_path, SCENARIO, "--reboot-at", "8", *FAULTS_FROM_HOST) as (emu, ports),
        host(tmp_path, SCENARIO, ports) as h,
    ):
        h.wait_for("-> tracking", 60)
        reboot = 8.0 + faults_t0(emu)  # [s] emulator time of the restart
        code = h.wait(60)
        wait_until(
            lambda: truth_after(truth_path, 0)[-1]["t"] > reboot + 1.5,
            30,
            "the emulator past the reboot",
            0.25,
        )
        truth = truth_after(truth_path, 0)
    emu.wait_for("emulator: ran", 10)
    check_host_survived(h, code)
    summary = h.summary()
    assert code == 1 and summary["end_state"] == "fault" and "rebooted" in summary["reason"], summary
    session = read_session(tmp_path / "session.mcap")
    states = supervisor_states(session)
    assert states[-1][1] == "fault" and states[-2][1] in ("tracking", "degraded"), states  # no ramp first
    track = next(t for t, s, _ in states if s == "tracking")
    assert world_time_of(truth, mono_of_session(session, track)) < reboot, "tracking began after the reboot"
    status = [m.payload for m in session.iter_messages("/chassis/status")]
    assert status[-1]["mode"] == "IDLE" and status[-1]["faults"] & (1 << 5), status[-1]
    e2e = summary["link"]["e2e"]
    assert sum(v for k, v in e2e.items() if k != "ok") >= 1, e2e
    counts = emulator_counts(emu.err)
    assert counts["firmware_reboots"] == 1, counts
    assert abs(truth[-1]["v_left"]) + abs(truth[-1]["v_right"]) < 1e-3
    sent = check_commands(session)
    assert sent["last"] == (0.0, 0.0) and sent["disable"] >= 1
    fault_t = states[-1][0]
    report(
        "chassis reboot",
        f"FAULT '{states[-1][2]}' at session {fault_t:.2f} s, e2e {e2e}, last status "
        f"{status[-1]['mode']} faults {status[-1]['faults']:#x}, exit {code}",
    )


def test_emulator_killed_mid_run_the_host_stops_in_fault(tmp_path):
    """SIGKILL of the emulator while tracking: both its ptys vanish at once.

    Expected: the host's link sees the port vanish (``disconnects`` = 1, later sends counted as
    ``tx_dropped.disconnected``); with telemetry and GNSS both gone the estimate's uncertainty grows
    past its bound (or the telemetry passes telemetry_stop_after, whichever is first), so the
    supervisor stops within 0.5 s (+ stall margin) and ends in FAULT (exit 1); the host keeps
    trying to reopen the port without crashing and closes a readable log. (The chassis is gone; a
    real one's watchdog would stop it.)
    """
    log = tmp_path / "session.mcap"
    with emulator(tmp_path, SCENARIO) as (emu, ports), host(tmp_path, SCENARIO, ports) as h:
        h.wait_for("-> tracking", 60)
        wait_tracked(log, 3.0, 60)
        emu.process.kill()
        emu.wait(10)
        code = h.wait(30)
    check_host_survived(h, code)
    summary = h.summary()
    assert code == 1 and summary["end_state"] == "fault", summary
    assert "telemetry silent" in summary["reason"] or "uncertainty" in summary["reason"], summary["reason"]
    assert summary["link"]["disconnects"] == 1 and summary["link"]["tx_dropped"].get("disconnected", 0) > 0
    session = read_session(log)
    assert not session.truncated
    states = supervisor_states(session)
    stop_t = next(t for t, s, _ in states if s == "stopping")
    last_telemetry = session_seconds(
        session, [m.t_ns for m in session.iter_messages("/chassis/odometry")][-1]
    )
    assert 0.0 < stop_t - last_telemetry <= 0.5 + STALL
    report(
        "emulator SIGKILL",
        f"stopping {stop_t - last_telemetry:.2f} s after the last telemetry ({summary['reason']}), "
        f"exit {code}, tx dropped {summary['link']['tx_dropped']}",
    )
    check_commands(session)


def test_a_port_that_vanishes_and_comes_back_is_reopened_and_holds_the_robot_stopped(tmp_path, cable_factory):
    """The chassis' USB adapter unplugged for ~1.5 s and plugged in again (a pty cable behind a
    udev-style symlink: the host's pty closed and its name removed, then a new pty and name).

    Expected (``--on-fault wait``): the host's link notices the vanished port, telemetry goes
    silent, the supervisor stops and holds FAULT; the chassis (still running) stops on its watchdog.
    When the port comes back the link reopens it (``reconnects`` = 1), telemetry is logged again,
    and the host sends only zero commands: FAULT is left by an operator, never by a cable. Ctrl-C
    then ends the session (exit 1), sending DISABLE.
    """
    log = tmp_path / "session.mcap"
    truth_path = tmp_path / "truth.mcap"
    with emulator(tmp_path, SCENARIO) as (emu, ports):
        cable = cable_factory(ports["chassis"], tmp_path / "ttyCHASSIS")
        with host(tmp_path, SCENARIO, dict(ports, chassis=str(cable.name)), "--on-fault", "wait") as h:
            h.wait_for("-> tracking", 60)
            wait_tracked(log, 3.0, 60)
            unplugged_ns = time.monotonic_ns()
            cable.unplug()
            h.wait_for("-> fault", 30)
            wait_until(lambda: time.monotonic_ns() - unplugged_ns > 1.5e9, 10, "1.5 s unplugged")
            cable.replug()
            replugged_ns = time.monotonic_ns()

            def telemetry_back() -> bool:
                s = read_session(log)
                t0 = int(s.metadata["clock"]["monotonic_t0_ns"]) - int(s.metadata["clock"]["unix_t0_ns"])
                odo = [m.t_ns + t0 for m in s.iter_messages("/chassis/odometry")]
                return sum(1 for t in odo if t > replugged_ns) > 50

            wait_until(telemetry_back, 30, "telemetry after the port came back", interval=0.5)
            h.signal(signal.SIGINT)
            code = h.wait(30)
        wait_until(
            lambda: truth_after(truth_path, replugged_ns + 1_000_000_000), 20, "truth after the replug", 0.25
        )
        truth = truth_after(truth_path, unplugged_ns)
    check_host_survived(h, code)
    summary = h.summary()
    assert code == 1 and summary["end_state"] == "fault", summary
    assert (summary["link"]["disconnects"], summary["link"]["reconnects"]) == (1, 1), summary["link"]
    session = read_session(log)
    assert not session.truncated
    moving = [r for r in truth if abs(r["v_left"]) + abs(r["v_right"]) > 1e-3]
    stopped_after = (moving[-1]["t_ns"] - unplugged_ns) / 1e9 if moving else 0.0
    assert truth[0]["v"] > 0.05 and stopped_after < CHASSIS_STOP + STALL, stopped_after
    assert not [r for r in truth if r["t_ns"] > replugged_ns and abs(r["v"]) > 1e-3], "moved after the replug"
    sent = check_commands(session)
    assert sent["last"] == (0.0, 0.0)
    t_offset = int(session.metadata["clock"]["monotonic_t0_ns"]) - int(
        session.metadata["clock"]["unix_t0_ns"]
    )
    decoded_after = [m for m in session.iter_messages("/raw/chassis/tx") if m.t_ns + t_offset > replugged_ns]
    assert decoded_after, "nothing sent to the chassis after the port came back"
    assert sent["disable"] >= 1
    report(
        "port unplugged 1.5 s",
        f"link disconnects/reconnects {summary['link']['disconnects']}/"
        f"{summary['link']['reconnects']}, wheels at rest {stopped_after:.2f} s after the unplug, "
        f"{len(decoded_after)} tx chunks after the replug (all zero), exit {code}",
    )

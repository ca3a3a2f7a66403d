"""``orchard-hil run`` against ``python3 -m emulator`` in separate processes, over real ptys.

Behaviour under faults is asserted on logged data and on the emulator's own clock (its truth file,
stamped with the same monotonic clock), with margins for this machine's stalls; never on tight
wall-clock bounds.
"""

from __future__ import annotations

import math
import signal
import time

import pytest
from procs import CONFIGS, FAULTS_FROM_HOST, emulator, host

from orchard_hil.log import read_session
from protocols import codec
from protocols.framing import FrameDecoder
from protocols.messages import Control, ControlAction, DriveCommand

pytestmark = [pytest.mark.e2e, pytest.mark.realtime]

SCENARIO = CONFIGS / "ci_short.toml"


def supervisor_states(session) -> list[tuple[float, str, str]]:
    t0 = int(session.metadata["clock"]["unix_t0_ns"])
    return [
        ((m.t_ns - t0) / 1e9, m.payload["state"], m.payload["reason"])
        for m in session.iter_messages("/supervisor/state")
    ]


def sent_messages(session) -> list:
    """Every frame the host sent, decoded again from the raw bytes it logged."""
    decoder = FrameDecoder()
    out = []
    for m in session.iter_messages("/raw/chassis/tx"):
        for can_id, data in decoder.feed(m.payload):
            out.append(codec.decode(can_id, data)[0])
    return out


def wait_until(predicate, timeout: float, what: str, interval: float = 0.05) -> None:
    """Poll ``predicate`` every ``interval`` [s] until true. A predicate that reads a whole session
    log (~0.1-0.3 s of CPU for a few seconds of a live session) gets a longer interval: polled every
    50 ms it would take one of the two cores from the host and the emulator it watches."""
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            raise TimeoutError(what)
        time.sleep(interval)


def truth_after(path, t_ns: int) -> list[dict]:
    s = read_session(path)
    rows = [dict(m.payload, t_ns=m.payload["t_mono_ns"]) for m in s.iter_messages("/truth")]
    return [r for r in rows if r["t_ns"] >= t_ns]  # t_ns: the monotonic clock of the sample


def test_ctrl_c_ramps_to_zero_disables_and_closes_the_log(operator_stop_session):
    """SIGINT while tracking (the shared session of tests/conftest.py)."""
    run = operator_stop_session
    assert run.code == 0, run.stderr[-10:]
    assert run.summary["end_state"] == "stopped" and "operator stop" in run.summary["reason"]
    session = read_session(run.log)
    assert not session.truncated
    sent = sent_messages(session)
    last_drive = [m for m in sent if isinstance(m, DriveCommand)][-1]
    assert (last_drive.v, last_drive.w) == (0.0, 0.0)
    assert Control(ControlAction.DISABLE) in sent[-4:]
    states = [s for _, s, _ in supervisor_states(session)]
    assert states[-2:] == ["stopping", "stopped"]


def test_kill_9_of_the_host_stops_the_wheels_within_the_watchdog_and_the_log_reads(tmp_path):
    with emulator(tmp_path, SCENARIO) as (emu, ports), host(tmp_path, SCENARIO, ports) as h:
        h.wait_for("-> tracking", 30)
        log = tmp_path / "session.mcap"
        wait_until(lambda: log.exists() and log.stat().st_size > 80_000, 30, "log grows while tracking")
        killed_ns = time.monotonic_ns()
        h.process.kill()
        h.wait(10)
        truth = tmp_path / "truth.mcap"
        wait_until(
            lambda: len(truth_after(truth, killed_ns + 1_500_000_000)) > 0,
            20,
            "truth recorded after the kill",
            interval=0.25,
        )
        after = truth_after(truth, killed_ns)
    moving = [r for r in after if abs(r["v_left"]) + abs(r["v_right"]) > 1e-3]
    stopped_at = (moving[-1]["t_ns"] - killed_ns) / 1e9 if moving else 0.0
    # watchdog 0.25 s + a ramp from <= 1.2 m/s at 6 m/s^2 (0.2 s) + motor lag, + 0.5 s for machine stalls
    assert stopped_at < 0.25 + 0.2 + 0.3 + 0.5, f"wheels still turning {stopped_at:.2f} s after the host died"
    assert after[0]["v"] > 0.05, "the robot was moving when the host was killed"
    session = read_session(log)
    assert session.count("/tick/inputs") >= 50 and session.count("/control/command") >= 50
    assert session.truncated  # killed: no footer, but every complete chunk is there


def test_emulator_disconnect_stops_the_host_which_reconnects(tmp_path):
    with (
        emulator(tmp_path, SCENARIO, "--disconnect", "6:9", *FAULTS_FROM_HOST) as (emu, ports),
        host(tmp_path, SCENARIO, ports, "--on-fault", "wait") as h,
    ):
        h.wait_for("-> tracking", 30)
        h.wait_for("-> fault", 30)
        log = tmp_path / "session.mcap"

        # the link comes back 9 s after the host's first frame: wait until the log shows telemetry again
        def telemetry_resumed() -> bool:
            s = read_session(log)
            t = [m.t_ns for m in s.iter_messages("/chassis/odometry")]
            gaps = [b - a for a, b in zip(t, t[1:])]
            return bool(gaps) and max(gaps) > 1e9 and t[-1] - t[gaps.index(max(gaps)) + 1] > 0.5e9

        wait_until(telemetry_resumed, 30, "telemetry after the disconnect", interval=0.5)
        h.signal(signal.SIGINT)
        code = h.wait(30)
    assert code == 1  # the session ended in FAULT: a lost link is a fault
    session = read_session(log)
    odo = [m.t_ns for m in session.iter_messages("/chassis/odometry")]
    gaps = [(b - a, a) for a, b in zip(odo, odo[1:])]
    gap, last_before = max(gaps)
    assert gap > 2e9
    t0 = int(session.metadata["clock"]["unix_t0_ns"])
    stop = next((t, r) for t, s, r in supervisor_states(session) if s == "stopping")
    lost_for = stop[0] - (last_before - t0) / 1e9
    assert lost_for <= 0.5 + 0.3, f"stopped {lost_for:.2f} s after telemetry was lost ({stop[1]})"
    sent = sent_messages(session)
    assert all(math.isfinite(m.v) and math.isfinite(m.w) for m in sent if isinstance(m, DriveCommand))


def test_gnss_outage_stops_when_configured_to(tmp_path):
    scenario = tmp_path / "stop_on_gnss_loss.toml"
    scenario.write_text(
        SCENARIO.read_text().replace("[loop]", '[supervisor]\non_gnss_loss = "stop"\n\n[loop]')
    )
    with (
        emulator(tmp_path, scenario, "--gnss-outage", "7:30", *FAULTS_FROM_HOST) as (emu, ports),
        host(tmp_path, scenario, ports) as h,
    ):
        code = h.wait(120)
        summary = h.summary()
    assert code == 1 and summary["end_state"] == "fault" and "GNSS" in summary["reason"]
